"""`ID_OR_DIR[@REV]` arguments: parse a Hub id, and resolve it (or a local folder) to a local folder."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ldt.core.errors import UsageError
from ldt.hub.errors import HubError, NotFoundError, hub_error, is_transient, offline, with_retries
from ldt.core.locks import read_lock

# A Hub id is `namespace/name` (letters, digits, `-`, `_`, `.`); `@REV` may follow.
REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")
DATASET_TAG = "v3.0"  # lerobot's CODEBASE_VERSION: the tag its loader resolves (checked in _dataset_revision)


@dataclass(frozen=True)
class Resolved:
    """A dataset or checkpoint as a local folder, with the id and revision it came from."""

    repo_id: str  # Hub id, or the folder path as given when local
    root: Path
    revision: str | None = None  # commit hash when it came from the Hub
    local: bool = True

    def record(self, content_hash: str | None = None) -> dict:
        """The provenance record of this input: `{repo_id, revision, hash}`, plus `local: true` (and the
        absolute path) for a folder that never came from the Hub; `ldt push` checks these records."""
        rec: dict = {"repo_id": self.repo_id, "revision": self.revision}
        if content_hash is not None:
            rec["hash"] = content_hash
        if self.local:
            rec.update(repo_id=str(self.root), local=True)
        return rec


def parse_id(spec: str) -> tuple[str, str | None]:
    """`user/name@rev` -> ("user/name", "rev"); no `@` -> revision None."""
    repo_id, _, rev = spec.partition("@")
    return repo_id, (rev or None)


def is_repo_id(spec: str) -> bool:
    return bool(REPO_ID.match(parse_id(spec)[0]))


def folder_kind(root: Path) -> str:
    """"dataset" for a LeRobotDataset folder, "model" for a checkpoint folder; a UsageError otherwise."""
    if (root / "meta" / "info.json").is_file():
        return "dataset"
    has_weights = any(root.glob("*.safetensors")) or any(root.glob("*.zip"))
    if has_weights and ((root / "config.json").is_file() or any(root.glob("*.zip"))):
        return "model"
    raise UsageError(f"{root}: neither a LeRobotDataset (meta/info.json) nor a checkpoint "
                     f"(config.json + *.safetensors, or an SB3 *.zip)")


def _dataset_revision(repo_id: str, revision: str | None) -> str:
    """The revision lerobot's loader would take: REV if given, else its codebase-version tag."""
    if revision:
        return revision
    if offline():
        return DATASET_TAG  # the cache remembers which commit the tag pointed to when it was fetched
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.utils import get_safe_version

    try:
        return with_retries(lambda: get_safe_version(repo_id, CODEBASE_VERSION), f"refs of {repo_id}")
    except RuntimeError as err:  # lerobot: "no version tag"; a repo not pushed by lerobot / ldt
        raise HubError(f"dataset {repo_id!r} has no {CODEBASE_VERSION} tag, so lerobot cannot load it; "
                       f"pass {repo_id}@main to take the branch as is") from err
    except Exception as err:  # noqa: BLE001
        if not is_transient(err):
            raise
        return DATASET_TAG  # Hub unreachable: snapshot_download falls back to the cached tag, if any


def download(repo_id: str, repo_type: str, revision: str | None) -> Resolved:
    """Fetch (or, offline, find) a repo snapshot in the Hub cache; the folder name is its commit hash."""
    from huggingface_hub import snapshot_download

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
        raise hub_error(err, repo_id, repo_type, "resolving") from err
    root = Path(path)
    return Resolved(repo_id=repo_id, root=root, revision=root.name, local=False)


def _resolve(id_or_dir: str, repo_type: str, noun: str) -> Resolved:
    path = Path(id_or_dir)
    if path.exists():
        return Resolved(repo_id=str(path), root=path.resolve())
    if not is_repo_id(id_or_dir):
        raise NotFoundError(f"{noun} {id_or_dir!r}: no such folder, and not a Hub id (namespace/name[@revision])")
    repo_id, revision = parse_id(id_or_dir)
    try:
        return download(repo_id, repo_type, revision)
    except NotFoundError:
        if offline() and "@" not in id_or_dir:  # `mine/vae` reads as a folder and as an id: say both were tried
            raise NotFoundError(f"{noun} {id_or_dir!r}: no local folder {path.absolute()}, and the Hub id "
                                f"{repo_id} is not in the local Hub cache (HF_HUB_OFFLINE=1); check the path, or "
                                f"fetch the id with network: ldt pull {repo_id}") from None
        raise


def resolve_dataset(id_or_dir: str) -> Resolved:
    """A local dataset folder, or a Hub dataset id (`user/name[@rev]`, default lerobot's v3.0 tag) in the cache.

    A local folder is read-locked first (ldt.core.locks): a republish (`collect --resume`) waits until this verb has
    read it, so it reads the old copy whole or the new one, never a mix.
    """
    if Path(id_or_dir).exists() or not is_repo_id(id_or_dir):
        read_lock(Path(id_or_dir))
    return _resolve(id_or_dir, "dataset", "dataset")


def resolve_checkpoint(id_or_dir: str) -> Resolved:
    """A local checkpoint folder, or a Hub model id (`user/name[@rev]`) fetched into the cache."""
    return _resolve(id_or_dir, "model", "checkpoint")


__all__ = ["Resolved", "parse_id", "is_repo_id", "folder_kind", "resolve_dataset", "resolve_checkpoint", "download",
           "DATASET_TAG", "REPO_ID"]
