"""Atomic saves: a file or folder is written in a temporary sibling and renamed into place, whole.

A kill at any instant leaves the previous complete save: `atomic_write` / `atomic_write_text` (one file),
`atomic_dir` (a folder, swapped), `atomic_files` (each top-level file of a checkpoint), `staging_path` +
`swap_in` (a save written by several processes). A kill's leftovers are `.NAME.tmp-PID*` and
`.NAME.old-PID*` siblings; `remove_stale_tmp_siblings` and `tidy` clean them up (and `recover_dir` puts an
interrupted swap's previous copy back). A full disk is one line naming what was kept (ldt.core.diskfull).
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import time
from pathlib import Path
from typing import Callable, Iterator

from ldt.core.diskfull import guard

TMP_TAG = ".tmp-"
OLD_TAG = ".old-"  # the previous copy of a folder while atomic_dir swaps a new one in


def remove_stale_tmp_siblings(target: Path) -> list[Path]:
    """Remove `.NAME.tmp-PID*` siblings of `target` whose process is gone (left by a kill).

    A `.NAME.old-PID*` sibling (the previous copy during an `atomic_dir` swap) is put back by
    `recover_dir` when NAME itself is missing, else removed.
    """
    target = Path(target)
    removed = []
    parent = target.parent
    if not parent.is_dir():
        return removed
    recover_dir(target)
    prefixes = (f".{target.name}{TMP_TAG}", f".{target.name}{OLD_TAG}")
    for p in parent.iterdir():
        prefix = next((x for x in prefixes if p.name.startswith(x)), None)
        if prefix is None:
            continue
        pid_text = p.name[len(prefix):].split("-")[0].split(".")[0]
        if pid_text.isdigit() and pid_alive(int(pid_text)):
            continue
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def tidy(folder: Path) -> None:
    """Inside a run folder: put back what a kill cut mid-swap, remove stale temporary saves."""
    folder = Path(folder)
    names = set()
    for p in folder.iterdir():
        for tag in (TMP_TAG, OLD_TAG):
            if p.name.startswith(".") and tag in p.name:
                names.add(p.name[1:p.name.index(tag)])
    for name in names:
        remove_stale_tmp_siblings(folder / name)


def pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def tmp_sibling(target: Path, tag: str = TMP_TAG) -> Path:
    """A unique temporary path beside `target` (same filesystem, so os.replace is atomic)."""
    target = Path(target)
    return target.parent / f".{target.name}{tag}{os.getpid()}-{time.monotonic_ns()}"


def recover_dir(path: Path) -> bool:
    """Finish an `atomic_dir` swap that a kill cut between its two renames: put the previous copy back."""
    path = Path(path)
    if path.exists() or not path.parent.is_dir():
        return False
    olds = sorted(path.parent.glob(f".{path.name}{OLD_TAG}*"), key=lambda p: p.stat().st_mtime)
    if not olds:
        return False
    os.replace(olds[-1], path)
    return True


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Call `write(tmp)` on a temporary sibling file, fsync it, then rename it onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(path)
    try:
        with guard(path, tmp, kept=_kept(path)):  # a full disk: one line, `path` as it was
            write(tmp)
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_dir(path: Path, create: bool = True) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces `path` whole (the old one is removed after).

    A kill while the body runs leaves `path` untouched; a kill between the two renames leaves the old copy
    as `.NAME.old-PID-*`, which `recover_dir` (called by `remove_stale_tmp_siblings`) puts back.
    `create=False` yields the path without making it, for writers that refuse an existing folder
    (lerobot's dataset_tools create their `output_dir` themselves).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp_siblings(path)
    tmp = tmp_sibling(path)
    with guard(path, tmp, kept=_kept(path)):  # a full disk: one line, `path` as it was, the partial copy gone
        if create:
            tmp.mkdir()
        try:
            yield tmp
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        swap_in(tmp, path)


def rename_once(tmp: Path, final: Path) -> bool:
    """Rename the finished folder `tmp` to `final`; False (tmp dropped) when `final` is already there whole.

    Two processes of the same deterministic plan can finish one shard (a worker of a killed run that had not yet
    seen its leader go): the first rename wins and the second copy, the same data, is removed.
    """
    try:
        tmp.rename(final)
        return True
    except OSError as err:
        if not final.is_dir() or err.errno not in (errno.ENOTEMPTY, errno.EEXIST):  # a finished twin won
            raise
        shutil.rmtree(tmp, ignore_errors=True)
        return False


def _kept(path: Path) -> str:
    return f"the previous {path.name} is kept" if path.exists() else f"nothing was written to {path}"


def staging_path(path: Path) -> Path:
    """A fixed temporary sibling of `path`, for a save written by several processes (one name for all).

    The caller empties it first; a kill leaves it behind, and `remove_stale_tmp_siblings` removes it.
    """
    path = Path(path)
    return path.parent / f".{path.name}{TMP_TAG}staging"


def swap_in(tmp: Path, path: Path) -> None:
    """Replace folder `path` by the complete folder `tmp` (same parent), keeping the old one until done."""
    tmp, path = Path(tmp), Path(path)
    _fsync_tree(tmp)
    old = None
    if path.exists():
        old = tmp_sibling(path, OLD_TAG)
        os.replace(path, old)
    os.replace(tmp, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_files(folder: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success each file written there replaces its namesake in `folder`.

    For a checkpoint's top-level files (model.safetensors, config.json, README.md, ...): each one is
    renamed into place whole, so a kill never leaves a truncated file; files the body did not write stay.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(folder)
    tmp.mkdir()
    try:
        with guard(folder, tmp, kept=f"every file of the previous save in {folder} is kept"):
            yield tmp
            _fsync_tree(tmp)
            for src in sorted(tmp.rglob("*")):
                if src.is_file():
                    dst = folder / src.relative_to(tmp)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(src, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def save_pretrained_atomic(model, out: Path, **kwargs) -> None:
    """`model.save_pretrained(out)` (huggingface_hub's mixin) with each file renamed into place whole."""
    with atomic_files(out) as tmp:
        model.save_pretrained(tmp, **kwargs)


def _fsync_tree(root: Path) -> None:
    for p in Path(root).rglob("*"):
        if p.is_file():
            with open(p, "rb") as fh:
                os.fsync(fh.fileno())


__all__ = ["TMP_TAG", "OLD_TAG", "remove_stale_tmp_siblings", "tidy", "tmp_sibling", "recover_dir", "rename_once", "pid_alive",
           "atomic_write_text", "atomic_write", "atomic_dir", "staging_path", "swap_in", "atomic_files",
           "save_pretrained_atomic"]
