"""Hub I/O: resolve `ID_OR_DIR[@REV]` arguments to local folders; `ldt push` / `ldt pull`."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from ldt.cli import CliError

log = logging.getLogger(__name__)
T = TypeVar("T")

# Top-level folders of a checkpoint that stay local: resume state (`ldt train-policy` keeps every
# intermediate SB3 zip in checkpoints/, `ldt train` its optimiser in training_state/) and
# huggingface_hub's download metadata (.cache/).
LOCAL_ONLY_DIRS = ("checkpoints", "training_state", ".cache", "__pycache__")

# A Hub id is `namespace/name` (letters, digits, `-`, `_`, `.`); `@REV` may follow.
_REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")
DATASET_TAG = "v3.0"  # lerobot's CODEBASE_VERSION: the tag its loader resolves (checked in _dataset_revision)


@dataclass(frozen=True)
class Resolved:
    """A dataset or checkpoint as a local folder, with the id and revision it came from."""

    repo_id: str  # Hub id, or the folder path as given when local
    root: Path
    revision: str | None = None  # commit hash when it came from the Hub
    local: bool = True


@dataclass
class HubConfig:
    """Retry policy for the network calls of push and pull."""

    retries: int = 4  # attempts after the first, for 5xx / 429 / connection errors
    backoff_s: float = 1.0  # first wait; doubles every retry (1, 2, 4, 8 s)


DEFAULT_CONFIG = HubConfig()


class HubError(CliError):
    """A Hub failure the user can act on (auth, not found, offline); printed as one line."""


class NotFoundError(HubError, FileNotFoundError):
    """No such folder, repo, revision, or cached copy; also a FileNotFoundError for callers that catch that."""


@dataclass(frozen=True)
class PushResult:
    repo_id: str
    repo_type: str  # "dataset" | "model"
    commit: str  # the commit the push made (or the unchanged head when nothing changed)
    url: str


# --------------------------------------------------------------------------------------------------
# ids, folders and errors


def parse_id(spec: str) -> tuple[str, str | None]:
    """`user/name@rev` -> ("user/name", "rev"); no `@` -> revision None."""
    repo_id, _, rev = spec.partition("@")
    return repo_id, (rev or None)


def is_repo_id(spec: str) -> bool:
    return bool(_REPO_ID.match(parse_id(spec)[0]))


def folder_kind(root: Path) -> str:
    """"dataset" for a LeRobotDataset folder, "model" for a checkpoint folder; a CliError otherwise."""
    if (root / "meta" / "info.json").is_file():
        return "dataset"
    has_weights = any(root.glob("*.safetensors")) or any(root.glob("*.zip"))
    if has_weights and ((root / "config.json").is_file() or any(root.glob("*.zip"))):
        return "model"
    raise CliError(f"{root}: neither a LeRobotDataset (meta/info.json) nor a checkpoint "
                   f"(config.json + *.safetensors, or an SB3 *.zip)")


def _offline() -> bool:
    from huggingface_hub import constants

    return bool(constants.HF_HUB_OFFLINE)


def _status(err: BaseException) -> int | None:
    response = getattr(err, "response", None)
    return getattr(response, "status_code", None)


def _transient(err: BaseException) -> bool:
    import httpx

    # snapshot_download reports the HTTP error it met as the cause of a LocalEntryNotFoundError
    while type(err).__name__ == "LocalEntryNotFoundError" and err.__cause__ is not None:
        err = err.__cause__
    if isinstance(err, (httpx.ConnectError, httpx.TimeoutException, httpx.RemoteProtocolError)):
        return True
    status = _status(err)
    return status is not None and (status >= 500 or status == 429)


def with_retries(fn: Callable[[], T], what: str, config: HubConfig | None = None) -> T:
    """Call fn, retrying transient HTTP errors (5xx, 429, connection) with exponential backoff."""
    config = config or DEFAULT_CONFIG
    for attempt in range(config.retries + 1):
        try:
            return fn()
        except Exception as err:  # noqa: BLE001 - only transient ones are retried, the rest re-raised
            if attempt == config.retries or not _transient(err):
                raise
            wait = config.backoff_s * 2**attempt
            log.warning("%s: %s; retry %d/%d in %.1fs", what, _one_line(err), attempt + 1, config.retries, wait)
            time.sleep(wait)
    raise AssertionError("unreachable")


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:300]


def _hub_error(err: BaseException, repo_id: str, repo_type: str, action: str) -> HubError:
    """Turn a huggingface_hub / httpx error into one line saying which of 401 / 403 / 404 / ... it was."""
    from huggingface_hub.errors import (
        EntryNotFoundError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    where = f"{repo_type} {repo_id!r}"
    # snapshot_download wraps the HTTP error it met in a LocalEntryNotFoundError: look through it
    cause = err
    while isinstance(cause, LocalEntryNotFoundError) and cause.__cause__ is not None:
        cause = cause.__cause__
    status = _status(cause)
    if isinstance(cause, RevisionNotFoundError):
        return NotFoundError(f"{action} {where}: revision not found on the Hub (404)")
    if isinstance(cause, EntryNotFoundError) and not isinstance(cause, LocalEntryNotFoundError):
        return NotFoundError(f"{action} {where}: file not found on the Hub (404)")
    if isinstance(cause, RepositoryNotFoundError):
        if status == 401:
            return NotFoundError(f"{action} {where}: not found or private (401: no token was accepted for it); "
                                 f"check the id, and set HF_TOKEN if the repo is private")
        return NotFoundError(f"{action} {where}: not found on the Hub (404); check the id and repo type, "
                             f"or whether your token can read it if it is private")
    if isinstance(cause, HfHubHTTPError) and status == 401:
        return HubError(f"{action} {where}: the Hub rejected the token (401: invalid or expired); "
                        f"check HF_TOKEN or run `hf auth login`")
    if isinstance(cause, HfHubHTTPError) and status == 403:
        return HubError(f"{action} {where}: forbidden (403): the token lacks permission "
                        f"(a read-only token, or a namespace it cannot write to)")
    if isinstance(cause, (OfflineModeIsEnabled, LocalEntryNotFoundError)) or _offline():
        return NotFoundError(f"{action} {where}: not in the local Hub cache and HF_HUB_OFFLINE=1; "
                             f"with network, fetch it first: ldt pull {repo_id}")
    if isinstance(cause, HfHubHTTPError) and status is not None:
        return HubError(f"{action} {where}: Hub error {status}: {_one_line(cause)}")
    if _transient(cause):  # connection refused / timed out, after the retries
        from huggingface_hub import constants

        return HubError(f"{action} {where}: cannot reach the Hub at {constants.ENDPOINT} "
                        f"({type(cause).__name__}); set HF_HUB_OFFLINE=1 to use only the local cache")
    return HubError(f"{action} {where}: {type(cause).__name__}: {_one_line(cause)}")


def _require_token() -> None:
    from huggingface_hub import get_token

    if not get_token():
        raise HubError("no Hub token: pushing needs one with write access; set HF_TOKEN or run `hf auth login`")


# --------------------------------------------------------------------------------------------------
# resolve: ID_OR_DIR -> local folder


def _dataset_revision(repo_id: str, revision: str | None) -> str:
    """The revision lerobot's loader would take: REV if given, else its codebase-version tag."""
    if revision:
        return revision
    if _offline():
        return DATASET_TAG  # the cache remembers which commit the tag pointed to when it was fetched
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.utils import get_safe_version

    try:
        return with_retries(lambda: get_safe_version(repo_id, CODEBASE_VERSION), f"refs of {repo_id}")
    except RuntimeError as err:  # lerobot: "no version tag"; a repo not pushed by lerobot / ldt
        raise HubError(f"dataset {repo_id!r} has no {CODEBASE_VERSION} tag, so lerobot cannot load it; "
                       f"pass {repo_id}@main to take the branch as is") from err
    except Exception as err:  # noqa: BLE001
        if not _transient(err):
            raise
        return DATASET_TAG  # Hub unreachable: snapshot_download falls back to the cached tag, if any


def _download(repo_id: str, repo_type: str, revision: str | None) -> Resolved:
    """Fetch (or, offline, find) a repo snapshot in the Hub cache; the folder name is its commit hash."""
    from huggingface_hub import snapshot_download

    action = "resolving"
    try:
        if repo_type == "dataset":
            revision = _dataset_revision(repo_id, revision)
        path = with_retries(
            lambda: snapshot_download(repo_id, repo_type=repo_type, revision=revision or "main"),
            f"download of {repo_id}",
        )
    except HubError:
        raise
    except Exception as err:  # noqa: BLE001 - mapped to one line naming the cause
        raise _hub_error(err, repo_id, repo_type, action) from err
    root = Path(path)
    return Resolved(repo_id=repo_id, root=root, revision=root.name, local=False)


def _resolve(id_or_dir: str, repo_type: str, noun: str) -> Resolved:
    path = Path(id_or_dir)
    if path.exists():
        return Resolved(repo_id=str(path), root=path.resolve())
    if not is_repo_id(id_or_dir):
        raise NotFoundError(f"{noun} {id_or_dir!r}: no such folder, and not a Hub id (namespace/name[@revision])")
    repo_id, revision = parse_id(id_or_dir)
    return _download(repo_id, repo_type, revision)


def resolve_dataset(id_or_dir: str) -> Resolved:
    """A local dataset folder, or a Hub dataset id (`user/name[@rev]`, default lerobot's v3.0 tag) in the cache."""
    return _resolve(id_or_dir, "dataset", "dataset")


def resolve_checkpoint(id_or_dir: str) -> Resolved:
    """A local checkpoint folder, or a Hub model id (`user/name[@rev]`) fetched into the cache."""
    return _resolve(id_or_dir, "model", "checkpoint")


def pull(spec: str, out: str | Path | None = None, revision: str | None = None,
         repo_type: str | None = None) -> Resolved:
    """Fetch `ID[@REV]` into the cache (so offline use of the id works later), and copy it to `out` if given."""
    repo_id, at_rev = parse_id(spec)
    if not is_repo_id(repo_id):
        raise CliError(f"{spec!r} is not a Hub id (namespace/name[@revision])")
    if revision and at_rev and revision != at_rev:
        raise CliError(f"two revisions given: {spec!r} and --revision {revision}")
    revision = revision or at_rev
    if out is not None and Path(out).exists() and any(Path(out).iterdir()):
        raise CliError(f"--out {out}: exists and is not empty")
    if repo_type is None:
        repo_type = _guess_repo_type(repo_id)
    resolved = _download(repo_id, repo_type, revision)
    if out is None:
        return resolved
    # the cache holds symlinks into its blob store; the copy gets the files themselves
    shutil.copytree(resolved.root, out, symlinks=False, dirs_exist_ok=True)
    return Resolved(repo_id=repo_id, root=Path(out).resolve(), revision=resolved.revision, local=False)


def _guess_repo_type(repo_id: str) -> str:
    """An id alone does not say dataset or model: take the one that exists (in the cache when offline)."""
    from huggingface_hub import HfApi, constants
    from huggingface_hub.errors import RepositoryNotFoundError

    if _offline():
        for repo_type in ("dataset", "model"):
            folder = Path(constants.HF_HUB_CACHE) / f"{repo_type}s--{repo_id.replace('/', '--')}"
            if folder.is_dir():
                return repo_type
        raise NotFoundError(f"pulling {repo_id!r}: not in the local Hub cache and HF_HUB_OFFLINE=1; "
                            f"with network, fetch it first: ldt pull {repo_id}")
    api = HfApi()
    for repo_type in ("dataset", "model"):
        try:
            with_retries(lambda: api.repo_info(repo_id, repo_type=repo_type), f"info of {repo_id}")
            return repo_type
        except RepositoryNotFoundError as err:
            last = err
        except Exception as err:  # noqa: BLE001 - 401 bad token, 403, 5xx after retries
            raise _hub_error(err, repo_id, repo_type, "pulling") from err
    raise _hub_error(last, repo_id, "dataset or model", "pulling")


# --------------------------------------------------------------------------------------------------
# push


@contextlib.contextmanager
def _card_check_by_commit() -> Iterator[None]:
    """Skip `RepoCard.validate` while lerobot pushes its card.

    It posts the card to the hard-coded public `https://huggingface.co/api/validate-yaml` whatever
    HF_ENDPOINT says, so it fails on any machine that cannot reach huggingface.co (and would send a
    private card to the public Hub from a private endpoint). Nothing is lost: `create_commit` validates
    every README.md it commits against the configured endpoint (`HfApi._validate_yaml`) anyway.
    """
    from unittest import mock

    from huggingface_hub.repocard import RepoCard

    # the card commit is meant to be empty (see push_dataset): hush the client's warning about it
    hf_log = logging.getLogger("huggingface_hub.hf_api")
    quiet = _DropMessage("No files have been modified since last commit")
    hf_log.addFilter(quiet)
    try:
        with mock.patch.object(RepoCard, "validate", lambda self, repo_type=None: None):
            yield
    finally:
        hf_log.removeFilter(quiet)


class _DropMessage(logging.Filter):
    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def filter(self, record: logging.LogRecord) -> bool:
        return self.text not in record.getMessage()


def _link_or_copy_tree(src: Path, dst: Path) -> None:
    """Stage a dataset without duplicating its data: hard-link data/ and videos/, copy the small rest.

    Only files lerobot never rewrites are linked, so nothing done in the staging folder can touch the
    original dataset's bytes.
    """
    for path in sorted(src.rglob("*")):
        if not path.is_file():
            continue
        rel = path.relative_to(src)
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel.parts[0] in ("data", "videos"):
            try:
                os.link(path, target)
                continue
            except OSError:  # another filesystem, or links not allowed
                pass
        shutil.copy2(path, target)


def _staging_dir(root: Path) -> tempfile.TemporaryDirectory:
    """A temporary folder beside the dataset (same filesystem, so hard links work), else in $TMPDIR."""
    try:
        return tempfile.TemporaryDirectory(prefix=".ldt-push-", dir=root.parent)
    except OSError:  # a read-only parent
        return tempfile.TemporaryDirectory(prefix="ldt-push-")


def _dataset_card_kwargs(root: Path) -> dict:
    """Tags, license and body of ldt's own card (README.md from datasets_cards/), for lerobot's card."""
    readme = root / "README.md"
    if not readme.is_file():
        return {"tags": ["ldt", "carracing"], "license": "apache-2.0"}
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(readme)
    tags = [t for t in (card.data.get("tags") or []) if t != "LeRobot"]  # lerobot adds its own
    for tag in ("ldt", "carracing"):
        if tag not in tags:
            tags.append(tag)
    return {"tags": tags, "license": card.data.get("license") or "apache-2.0",
            "dataset_description": card.text.strip()}


def push_dataset(root: Path, repo_id: str, private: bool = False, config: HubConfig | None = None) -> PushResult:
    """Publish a LeRobotDataset the way lerobot does (its `push_to_hub`, `v3.0` tag), in one commit.

    lerobot's push is an upload of the folder, then its card, then the tag. ldt stages the folder with
    the exact card lerobot will generate already in it as README.md (ldt's own card becomes its
    description), so the folder upload is the only commit: the card push then finds README.md
    unchanged and commits nothing, and the tag lands on that one commit.
    """
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import create_lerobot_dataset_card

    from huggingface_hub import HfApi

    card_kwargs = _dataset_card_kwargs(root)
    tags, license_ = card_kwargs.pop("tags"), card_kwargs.pop("license")
    with _staging_dir(root) as tmp:
        stage = Path(tmp) / "dataset"
        _link_or_copy_tree(root, stage)
        try:
            dataset = LeRobotDataset(repo_id, root=stage)
        except Exception as err:  # noqa: BLE001 - a broken folder is a user error
            raise CliError(f"{root}: not a readable LeRobotDataset ({_one_line(err)})") from err
        card = create_lerobot_dataset_card(tags=tags, dataset_info=dataset.meta.info, license=license_,
                                           repo_id=repo_id, **card_kwargs)
        (stage / "README.md").write_text(str(card), encoding="utf-8")  # what RepoCard.push_to_hub writes

        def push() -> None:
            with _card_check_by_commit():
                dataset.push_to_hub(tags=tags, license=license_, private=private or None, **card_kwargs)

        try:
            with_retries(push, f"push of {repo_id}", config)
            head = HfApi().repo_info(repo_id, repo_type="dataset", revision=CODEBASE_VERSION).sha
        except Exception as err:  # noqa: BLE001
            raise _hub_error(err, repo_id, "dataset", "pushing") from err
    url = f"{HfApi().endpoint}/datasets/{repo_id}"
    return PushResult(repo_id, "dataset", head, url)


def _model_card(root: Path, repo_id: str) -> bytes:
    """The checkpoint's README.md, with Hub metadata: library, tags, the datasets it was trained on, metrics."""
    from huggingface_hub import EvalResult, ModelCard

    config = json.loads((root / "config.json").read_text()) if (root / "config.json").is_file() else {}
    readme = root / "README.md"
    if readme.is_file():
        card = ModelCard.load(readme)
    else:
        kind = config.get("model_type") or ("sb3" if any(root.glob("*.zip")) else "checkpoint")
        card = ModelCard(f"---\n---\n\n# {repo_id}\n\nA `{kind}` checkpoint written by ldt "
                         f"for CarRacing-v3. Load it with "
                         f"`from_pretrained(\"{repo_id}\")` or pass `{repo_id}` to `ldt eval --policy`.\n")
    data = card.data
    data.library_name = data.get("library_name") or "ldt"
    tags = list(data.get("tags") or [])
    for tag in ("ldt", "carracing", str(config.get("model_type") or "")):
        if tag and tag not in tags:
            tags.append(tag)
    data.tags = tags
    datasets = [d["repo_id"] for d in (config.get("dataset"),) if isinstance(d, dict)
                and is_repo_id(str(d.get("repo_id", ""))) and not Path(str(d["repo_id"])).exists()]
    if datasets and not data.get("datasets"):
        data.datasets = datasets
    metrics = next((root / n for n in ("eval.json", "eval_results.json") if (root / n).is_file()), None)
    if metrics is not None and not data.get("eval_results"):
        m = json.loads(metrics.read_text())
        if "mean" in m:
            data.model_name = data.get("model_name") or repo_id.split("/")[-1]
            data.eval_results = [EvalResult(
                task_type="reinforcement-learning", task_name="reinforcement-learning",
                dataset_type="CarRacing-v3", dataset_name="CarRacing-v3", metric_type="mean_reward",
                metric_name="mean_reward", metric_value=f"{m['mean']:.2f} +/- {m.get('std', 0.0):.2f}")]
    return f"---\n{data.to_yaml()}\n---\n\n{card.text.lstrip()}".encode()


def push_checkpoint(root: Path, repo_id: str, private: bool = False, config: HubConfig | None = None) -> PushResult:
    """A checkpoint folder as a model repo, in one commit that also removes files the folder no longer has."""
    from huggingface_hub import CommitOperationAdd, CommitOperationDelete, HfApi

    api = HfApi()
    files = sorted(p for p in root.rglob("*")
                   if p.is_file() and p.relative_to(root).parts[0] not in LOCAL_ONLY_DIRS)
    card = _model_card(root, repo_id)

    def push() -> str:
        api.create_repo(repo_id, repo_type="model", private=private or None, exist_ok=True)
        remote = set(api.list_repo_files(repo_id, repo_type="model"))
        ops: list = [CommitOperationAdd(p.relative_to(root).as_posix(), p) for p in files
                     if p.relative_to(root).as_posix() != "README.md"]
        ops.append(CommitOperationAdd("README.md", card))
        local = {op.path_in_repo for op in ops}
        ops += [CommitOperationDelete(p) for p in sorted(remote - local - {".gitattributes"})]
        return api.create_commit(repo_id, ops, repo_type="model",
                                 commit_message=f"ldt push: {root.name}").oid

    try:
        head = with_retries(push, f"push of {repo_id}", config)
    except Exception as err:  # noqa: BLE001
        raise _hub_error(err, repo_id, "model", "pushing") from err
    return PushResult(repo_id, "model", head, f"{api.endpoint}/{repo_id}")


def push(folder: str | Path, repo_id: str, private: bool = False, config: HubConfig | None = None) -> PushResult:
    """Push a dataset or checkpoint folder to `repo_id`, choosing by what the folder holds."""
    root = Path(folder)
    if not root.is_dir():
        raise CliError(f"{folder}: no such folder")
    if not _REPO_ID.match(repo_id):
        raise CliError(f"--repo-id {repo_id!r}: not a Hub id (namespace/name)")
    kind = folder_kind(root)
    if _offline():
        raise HubError(f"pushing {repo_id!r}: HF_HUB_OFFLINE=1 forbids network access; unset it to push")
    _require_token()
    return (push_dataset if kind == "dataset" else push_checkpoint)(root.resolve(), repo_id, private, config)


# --------------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser, verb: str) -> None:
    if verb == "push":
        parser.add_argument("folder", metavar="DIR", help="a LeRobotDataset folder, or a checkpoint folder "
                            "(its checkpoints/ and training_state/ resume state stays local)")
        parser.add_argument("--repo-id", required=True, help="Hub id to push to, namespace/name")
        parser.add_argument("--private", action="store_true", help="create the repo private")
    else:
        parser.add_argument("id", metavar="ID[@REV]", help="Hub id of a dataset or checkpoint")
        parser.add_argument("--out", default=None,
                            help="folder to copy it into (default: only fetch it into the Hub cache)")
        parser.add_argument("--revision", default=None,
                            help="branch, tag or commit (default: lerobot's v3.0 tag for datasets, main for models)")
        parser.add_argument("--repo-type", choices=("dataset", "model"), default=None,
                            help="default: whichever exists on the Hub")


def run(args) -> int:
    if args.verb == "push":
        result = push(args.folder, args.repo_id, private=args.private)
        print(f"pushed {args.folder} -> {result.repo_type} {result.repo_id} @ {result.commit[:12]}  ({result.url})")
    else:
        resolved = pull(args.id, out=args.out, revision=args.revision, repo_type=args.repo_type)
        print(f"pulled {resolved.repo_id} @ {resolved.revision[:12]} -> {resolved.root}")
    return 0
