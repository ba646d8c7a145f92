"""Pushing a dataset or checkpoint folder to the Hub: staging, local inputs re-pointed at their Hub copies."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ldt.core.atomic import atomic_write_text
from ldt.core.errors import UsageError
from ldt.cards.checkpoints import model_card_for_push
from ldt.cards.datasets import lerobot_card_kwargs
from ldt.hub import provenance
from ldt.hub.targets import CONTENT_FILE, InputRepos, check_target, content_record, free_repo_id
from ldt.hub.card_compat import card_validation_by_commit
from ldt.hub.errors import HubConfig, HubError, hub_error, offline, one_line, require_token, with_retries
from ldt.hub.ids import REPO_ID, folder_kind

# Top-level folders of a checkpoint that stay local: resume state (`ldt train-policy` keeps every
# intermediate SB3 zip in checkpoints/, `ldt train` its optimiser in training_state/) and
# huggingface_hub's download metadata (.cache/).

# Top-level folders of a checkpoint that stay local: resume state (`ldt train-policy` keeps every
# intermediate SB3 zip in checkpoints/, `ldt train` its optimiser in training_state/) and
# huggingface_hub's download metadata (.cache/).
LOCAL_ONLY_DIRS = ("checkpoints", "training_state", ".cache", "__pycache__")


def _stays_local(rel: Path) -> bool:
    """Resume state, caches, and ldt's own markers (`.ldt_run.json`, `.ldt_push.json`) are never uploaded."""
    return rel.parts[0] in LOCAL_ONLY_DIRS or rel.parts[0].startswith(".ldt_")


@dataclass(frozen=True)
class PushResult:
    repo_id: str
    repo_type: str  # "dataset" | "model"
    commit: str  # the commit the push made (or the unchanged head when nothing changed)
    url: str
    reused: bool = False  # an input whose repo already held the same content: nothing was pushed


def _stage(src: Path, dst: Path) -> None:
    """Stage a folder without duplicating its bulk: hard-link data/, videos/ and weights, copy the small rest.

    Only files ldt and lerobot never rewrite in the stage are linked, so nothing done there can touch the
    original's bytes (metadata files are copies, rewritten freely).
    """
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        if not path.is_file() or _stays_local(rel):
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel.parts[0] in ("data", "videos") or path.suffix in (".safetensors", ".zip"):
            try:
                os.link(path, target)
                continue
            except OSError:  # another filesystem, or links not allowed
                pass
        shutil.copy2(path, target)


def _staging_dir(root: Path) -> tempfile.TemporaryDirectory:
    """A temporary folder beside the artefact (same filesystem, so hard links work), else in $TMPDIR."""
    try:
        return tempfile.TemporaryDirectory(prefix=".ldt-push-", dir=root.parent)
    except OSError:  # a read-only parent
        return tempfile.TemporaryDirectory(prefix="ldt-push-")


def push_dataset(root: Path, repo_id: str, private: bool = False, config: HubConfig | None = None) -> PushResult:
    """Publish a staged LeRobotDataset the way lerobot does (its `push_to_hub`, `v3.0` tag), in one commit.

    lerobot's push is an upload of the folder, then its card, then the tag. The stage already holds the
    exact card lerobot will generate as README.md (ldt's own card becomes its description), so the folder
    upload is the only commit: the card push then finds README.md unchanged and commits nothing, and the
    tag lands on that one commit.
    """
    from huggingface_hub import HfApi
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import create_lerobot_dataset_card

    card_kwargs = lerobot_card_kwargs(root)
    tags, license_ = card_kwargs.pop("tags"), card_kwargs.pop("license")
    try:
        dataset = LeRobotDataset(repo_id, root=root)
    except Exception as err:  # noqa: BLE001 - a broken folder is a user error
        raise UsageError(f"{root}: not a readable LeRobotDataset ({one_line(err)})") from err
    card = create_lerobot_dataset_card(tags=tags, dataset_info=dataset.meta.info, license=license_,
                                       repo_id=repo_id, **card_kwargs)
    (root / "README.md").write_text(str(card), encoding="utf-8")  # what RepoCard.push_to_hub writes

    def push() -> None:
        with card_validation_by_commit():
            dataset.push_to_hub(tags=tags, license=license_, private=private or None, **card_kwargs)

    try:
        with_retries(push, f"push of {repo_id}", config)
        head = HfApi().repo_info(repo_id, repo_type="dataset", revision=CODEBASE_VERSION).sha
    except Exception as err:  # noqa: BLE001
        raise hub_error(err, repo_id, "dataset", "pushing") from err
    return PushResult(repo_id, "dataset", head, f"{HfApi().endpoint}/datasets/{repo_id}")


def push_checkpoint(root: Path, repo_id: str, private: bool = False, config: HubConfig | None = None) -> PushResult:
    """A staged checkpoint folder as a model repo, in one commit that also removes files it no longer has."""
    from huggingface_hub import CommitOperationAdd, CommitOperationDelete, HfApi

    api = HfApi()
    (root / "README.md").write_bytes(model_card_for_push(root, repo_id))
    files = sorted(p for p in root.rglob("*") if p.is_file() and not _stays_local(p.relative_to(root)))

    def push() -> str:
        api.create_repo(repo_id, repo_type="model", private=private or None, exist_ok=True)
        remote = set(api.list_repo_files(repo_id, repo_type="model"))
        ops: list = [CommitOperationAdd(p.relative_to(root).as_posix(), p) for p in files]
        local = {op.path_in_repo for op in ops}
        ops += [CommitOperationDelete(p) for p in sorted(remote - local - {".gitattributes"})]
        return api.create_commit(repo_id, ops, repo_type="model",
                                 commit_message=f"ldt push: {root.name}").oid

    try:
        head = with_retries(push, f"push of {repo_id}", config)
    except Exception as err:  # noqa: BLE001
        raise hub_error(err, repo_id, "model", "pushing") from err
    return PushResult(repo_id, "model", head, f"{api.endpoint}/{repo_id}")


def _repoint_inputs(root: Path, stage: Path, kind: str, repos: InputRepos, with_inputs: bool, private: bool,
                    config: HubConfig | None, report: list) -> None:
    """Name every recorded input by its Hub id + revision in the staged metadata (the local folder is untouched)."""
    meta = provenance.read_metadata(stage, kind)
    local = [inp for inp in provenance.inputs_of(meta, kind) if inp.is_local()]
    if not local:
        return

    def push_input(folder: Path, inp: provenance.Input) -> None:
        local_hash = provenance.content_hash(folder, inp.kind)
        target = repos.target(folder, inp.label)
        try:
            held = check_target(target, inp.kind, inp.label, folder, local_hash)
        except HubError as err:
            raise HubError(f"{root}: {err}") from None
        if held is None:
            push(folder, target, private=private, config=config, with_inputs=True, input_repos=repos, report=report)
            return
        revision, record = held  # the same content is there already: name that revision, push nothing
        provenance.write_push_marker(folder, target, revision, record["content_hash"], local_hash)
        report.append(PushResult(target, "dataset" if inp.kind == "dataset" else "model", revision,
                                 record.get("url", ""), reused=True))

    def free_id(folder: Path, inp: provenance.Input) -> str:
        return free_repo_id(repos.target(folder, inp.label), inp.kind, provenance.content_hash(folder, inp.kind))

    for inp in local:
        provenance.repoint(root, inp, push_input if with_inputs else None, free_id)
    path = provenance.metadata_file(stage, kind)
    atomic_write_text(path, json.dumps(meta, indent=2) + "\n")  # a rename: never writes through a hard link


def push(folder: str | Path, repo_id: str, private: bool = False, config: HubConfig | None = None,
         with_inputs: bool = False, input_repos: InputRepos | None = None, report: list | None = None) -> PushResult:
    """Push a dataset or checkpoint folder to `repo_id`, choosing by what the folder holds.

    Inputs recorded as local must have been pushed first (or are, with `with_inputs`, each to the repo
    `input_repos` names, never over another artefact: ldt.hub.targets): the pushed metadata names each by Hub id
    and revision, so the artefact works from its id alone on another machine. `report` collects every repo
    pushed (or reused), inputs first.
    """
    root = Path(folder)
    if not root.is_dir():
        raise UsageError(f"{folder}: no such folder")
    if not REPO_ID.match(repo_id):
        raise UsageError(f"--repo-id {repo_id!r}: not a Hub id (namespace/name)")
    kind = folder_kind(root)
    if offline():
        raise HubError(f"pushing {repo_id!r}: HF_HUB_OFFLINE=1 forbids network access; unset it to push")
    require_token()
    root = root.resolve()
    local_hash = provenance.content_hash(root, kind)
    with _staging_dir(root) as tmp:
        stage = Path(tmp) / root.name
        _stage(root, stage)
        repos = input_repos or InputRepos(repo_id.split("/")[0])
        report = [] if report is None else report
        _repoint_inputs(root, stage, kind, repos, with_inputs, private, config, report)
        pushed_hash = provenance.content_hash(stage, kind)
        (stage / CONTENT_FILE).write_text(content_record(kind, pushed_hash, local_hash))  # what targets reads
        source = provenance.read_metadata(stage, kind).get("source") if kind == "dataset" else None
        result = (push_dataset if kind == "dataset" else push_checkpoint)(stage, repo_id, private, config)
    provenance.write_push_marker(root, result.repo_id, result.commit, pushed_hash, local_hash,
                            source=source if isinstance(source, dict) else None)
    report.append(result)
    return result


