"""Run folders: every verb owns its --out. Create / refuse / resume, atomic saves, cleanup of a failed start.

The one rule, for every trainer and for collect:
- `--out` missing or empty        -> created and marked as this verb's; a fresh run.
- `--out` marked by this verb      -> `--resume` continues it; without `--resume` it is refused.
- `--out` marked by another verb   -> refused, naming both verbs (even with `--resume`).
- `--out` non-empty and unmarked   -> refused: ldt did not make it, so nothing in it may be touched.
The marker (`MARKER`, JSON: kind + ldt version) is written before anything else, so a folder that a
failed start leaves behind is still recognisable; `claim` also removes it again if the run fails before
its first save (see `Run.fail`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from ldt.errors import OutputFolderError

MARKER = ".ldt_run.json"
TMP_TAG = ".tmp-"


def read_marker(folder: Path) -> dict | None:
    """The marker of a folder ldt made, or None. A marker that is not a JSON object counts as foreign."""
    path = Path(folder) / MARKER
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "kind" in data else None


def write_marker(folder: Path, kind: str, **extra) -> None:
    import ldt

    data = {"kind": kind, "ldt_version": ldt.__version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra}
    atomic_write_text(Path(folder) / MARKER, json.dumps(data, indent=2) + "\n")


def remove_stale_tmp_siblings(target: Path) -> list[Path]:
    """Remove `.NAME.tmp-PID*` siblings of `target` whose process is gone (left by a kill)."""
    target = Path(target)
    removed = []
    parent = target.parent
    if not parent.is_dir():
        return removed
    prefix = f".{target.name}{TMP_TAG}"
    for p in parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        pid_text = p.name[len(prefix):].split("-")[0].split(".")[0]
        if pid_text.isdigit() and _pid_alive(int(pid_text)):
            continue
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def tmp_sibling(target: Path) -> Path:
    """A unique temporary path beside `target` (same filesystem, so os.replace is atomic)."""
    target = Path(target)
    return target.parent / f".{target.name}{TMP_TAG}{os.getpid()}-{time.monotonic_ns()}"


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Call `write(tmp)` on a temporary sibling file, fsync it, then rename it onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(path)
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_dir(path: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces `path` whole (the old one is removed after)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_tmp_siblings(path)
    tmp = tmp_sibling(path)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if path.exists():
        old = tmp_sibling(path)
        os.replace(path, old)
    os.replace(tmp, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@dataclass
class Run:
    """A claimed --out folder. `resumed` says whether it held a run of this kind already."""

    out: Path
    kind: str
    resumed: bool
    created: bool  # this call created the folder (so a failure before the first save may delete it)
    saved: bool = False

    def mark_saved(self) -> None:
        """Call after the first complete save: from now on a failure leaves the folder for --resume."""
        self.saved = True

    def fail(self) -> None:
        """A failure before the first save: remove what this run created, so a rerun starts clean."""
        if self.created and not self.saved and self.out.exists():
            shutil.rmtree(self.out, ignore_errors=True)

    @contextlib.contextmanager
    def guard(self) -> Iterator["Run"]:
        """`with run.guard():` removes a folder created by this run if the body fails before any save."""
        try:
            yield self
        except BaseException:
            self.fail()
            raise


def describe(folder: Path) -> str:
    marker = read_marker(folder)
    return f"made by `ldt {marker['kind']}`" if marker else "not made by ldt"


def claim(out: Path, kind: str, resume: bool, *, flag: str = "--out",
          resumable: Callable[[Path], bool] | None = None) -> Run:
    """Claim `out` for a verb making `kind` (e.g. "train dt", "train-vae", "collect").

    `resumable(out)` tells whether the folder holds saved state to continue from; a folder of this kind
    without it (a start that died before its first save) is started afresh, with or without --resume.
    """
    out = Path(out)
    remove_stale_tmp_siblings(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{flag} {out}: exists and is a file, not a folder")
    existing = out.is_dir() and any(out.iterdir())
    if not existing:
        if resume:
            raise OutputFolderError(f"{flag} {out}: --resume given but there is no run to resume there")
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        write_marker(out, kind)
        return Run(out, kind, resumed=False, created=created)
    marker = read_marker(out)
    if marker is None:
        raise OutputFolderError(f"{flag} {out}: exists and was not made by ldt; refusing to write into it "
                                "(choose a new folder)")
    if marker["kind"] != kind:
        raise OutputFolderError(f"{flag} {out}: made by `ldt {marker['kind']}`, not by `ldt {kind}`; "
                                "refusing to write into it (choose a new folder)")
    has_state = resumable(out) if resumable is not None else True
    if not has_state:
        # a start that died before its first save: nothing to lose, begin again in place
        for p in out.iterdir():
            if p.name != MARKER:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        return Run(out, kind, resumed=False, created=False)
    if not resume:
        raise OutputFolderError(f"{flag} {out}: already holds an `ldt {kind}` run (use --resume to continue it, "
                                "or choose a new folder)")
    return Run(out, kind, resumed=True, created=False, saved=True)


def claim_file(path: Path, kind: str, force: bool = False, *, flag: str = "--out") -> None:
    """Refuse to overwrite a file that this verb did not write, unless `force` (e.g. `ldt eval --out F.json`).

    A file counts as ours when it is JSON whose top level has `"ldt_kind": kind`.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputFolderError(f"{flag} {path}: is a folder; give a file name (e.g. {path / 'eval.json'})")
    if not path.exists() or force:
        return
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        data = None
    if not (isinstance(data, dict) and data.get("ldt_kind") == kind):
        raise OutputFolderError(f"{flag} {path}: exists and was not written by `ldt {kind}`; "
                                "refusing to overwrite it (pass --force to overwrite)")


def make_temp_dir(prefix: str = "ldt-") -> Path:
    return Path(tempfile.mkdtemp(prefix=prefix))
