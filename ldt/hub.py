"""Hub I/O: resolve `ID_OR_DIR[@REV]` arguments to local folders; `ldt push` / `ldt pull` (issue 7)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Resolved:
    """A dataset or checkpoint as a local folder, with the id and revision it came from."""

    repo_id: str  # Hub id, or the folder path as given when local
    root: Path
    revision: str | None = None  # commit hash when it came from the Hub
    local: bool = True


def resolve_dataset(id_or_dir: str) -> Resolved:
    """A local dataset folder, or (issue 7) a Hub dataset id fetched into the cache."""
    path = Path(id_or_dir)
    if path.exists():
        return Resolved(repo_id=str(path), root=path.resolve())
    raise FileNotFoundError(f"dataset {id_or_dir!r}: no such folder (Hub ids arrive with issue 7)")


def resolve_checkpoint(id_or_dir: str) -> Resolved:
    """A local checkpoint folder, or (issue 7) a Hub model id fetched into the cache."""
    path = Path(id_or_dir)
    if path.exists():
        return Resolved(repo_id=str(path), root=path.resolve())
    raise FileNotFoundError(f"checkpoint {id_or_dir!r}: no such folder (Hub ids arrive with issue 7)")
