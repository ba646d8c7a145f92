"""A full disk while ldt writes: recognised under whatever a library wrapped it in, refused in one line.

Every save goes through `ldt.core.runs`' atomic helpers (a temporary sibling renamed into place), so a write that
runs out of space never touches the previous complete save; `guard` turns the error into one `DiskFullError`
line naming the target and removes the partial temporary copy, so it neither fills the disk further nor
blocks a rerun. The errno is often lost on the way up: torch raises `RuntimeError("... file write failed")`,
`datasets` wraps pyarrow's error in a `DatasetGenerationError`; so the chain of causes is searched, and a
write failure on a filesystem with (almost) no space left counts too.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from pathlib import Path
from typing import Iterator

from ldt.core.errors import LdtError

_ERRNOS = {errno.ENOSPC, errno.EDQUOT}
_TEXTS = ("no space left on device", "disk quota exceeded", "file write failed", "write failed")
NEARLY_FULL = 1 << 20  # bytes: below this, a failed write is taken for a full disk


class DiskFullError(LdtError):
    """The filesystem ran out of space (or quota) while ldt was writing; the previous save is intact."""


def free_bytes(path: Path) -> int | None:
    """Bytes available to this user on the filesystem holding `path` (its nearest existing parent)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        st = os.statvfs(path)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _chain(err: BaseException) -> Iterator[BaseException]:
    seen = set()
    while err is not None and id(err) not in seen and len(seen) < 20:
        seen.add(id(err))
        yield err
        err = err.__cause__ or err.__context__


def is_disk_full(err: BaseException, where: Path | None = None) -> bool:
    """Whether `err` (or anything it was raised from) is a write that found no space left."""
    for e in _chain(err):
        if isinstance(e, DiskFullError) or (isinstance(e, OSError) and e.errno in _ERRNOS):
            return True
        text = str(e).lower()
        if any(t in text for t in _TEXTS[:2]):
            return True
        if where is not None and any(t in text for t in _TEXTS[2:]):
            free = free_bytes(where)
            if free is not None and free < NEARLY_FULL:
                return True
    return False


def _remove(path: Path) -> None:
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


@contextlib.contextmanager
def guard(target: Path, *partial: Path, kept: str = "the previous save is kept") -> Iterator[None]:
    """Inside: a full disk becomes one `DiskFullError` naming `target`; the `partial` paths are removed first.

    `kept` says what is left as it was (e.g. "nothing was written to OUT" for a verb making a new folder).
    """
    try:
        yield
    except BaseException as err:
        if not is_disk_full(err, target):
            raise
        for p in partial:
            _remove(p)
        # an inner guard's message named a temporary path inside this one's copy: the outermost names the target
        free = free_bytes(target)
        left = f", {free // 1024} KiB free" if free is not None else ""
        raise DiskFullError(f"{target}: no space left on the device while writing it{left}; {kept}, and the "
                            "partial copy was removed: free some space and run the same command again") from None


__all__ = ["DiskFullError", "guard", "is_disk_full", "free_bytes"]
