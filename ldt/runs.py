"""Run folders: every verb owns its --out. Create / refuse / resume, atomic saves, cleanup of a failed start.

The one rule, for every trainer and for collect:
- `--out` missing or empty        -> created and marked as this verb's; a fresh run.
- `--out` marked by this verb      -> `--resume` continues it; without `--resume` it is refused.
- `--out` marked by another verb   -> refused, naming both verbs (even with `--resume`).
- `--out` non-empty and unmarked   -> refused: ldt did not make it, so nothing in it may be touched.
The marker (`MARKER`, JSON: kind + ldt version) is written before anything else, so a folder that a
failed start leaves behind is still recognisable; `claim` also removes it again if the run fails before
its first save (see `Run.fail`).

`--resume` also checks the run's inputs by content: `Run.record_inputs` stores what the first run read
(dataset id / revision / hash, encoder hash) in the marker, `Run.check_inputs` refuses a resume whose inputs
differ, naming what changed. Saves go to a temporary sibling that is renamed into place (`atomic_write`,
`atomic_files`, `atomic_dir`), so a kill at any instant leaves the previous complete save.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from ldt.diskfull import guard
from ldt.errors import ContractError, DataError, OutputFolderError
from ldt.locks import hold

MARKER = ".ldt_run.json"
TMP_TAG = ".tmp-"
OLD_TAG = ".old-"  # the previous copy of a folder while atomic_dir swaps a new one in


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


def update_marker(folder: Path, **fields) -> None:
    """Add fields to an existing marker (e.g. the inputs of the first run)."""
    data = read_marker(folder) or {}
    data.update(fields)
    atomic_write_text(Path(folder) / MARKER, json.dumps(data, indent=2) + "\n")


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
        if pid_text.isdigit() and _pid_alive(int(pid_text)):
            continue
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def refuse_existing(out: Path, flag: str = "--out") -> None:
    """For verbs that only ever write a new folder (relabel, merge, split): a killed run's temporary siblings
    are removed, an existing `out` is refused before any work starts."""
    out = Path(out)
    hold(out, flag)  # one writer per folder (ldt.locks): a second process on this --out is refused here
    remove_stale_tmp_siblings(out)
    if out.exists():
        raise OutputFolderError(f"{flag} {out}: already exists; choose a new folder")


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


@dataclass
class Run:
    """A claimed --out folder. `resumed` says whether it held a run of this kind already."""

    out: Path
    kind: str
    resumed: bool
    created: bool  # this call created the folder (so a failure before the first save may delete it)
    saved: bool = False
    resumable: Callable[[Path], bool] | None = None  # the folder holds a save (then a failure keeps it)

    def mark_saved(self) -> None:
        """Call after the first complete save: from now on a failure leaves the folder for --resume."""
        self.saved = True

    def fail(self) -> None:
        """A failure before the first save: remove what this run created, so a rerun starts clean."""
        if not (self.created and not self.saved and self.out.exists()):
            return
        if self.resumable is not None and self.resumable(self.out):
            return  # something was saved after all: it is --resume's now
        shutil.rmtree(self.out, ignore_errors=True)

    def create(self) -> None:
        """Make and mark the folder of a run claimed with `create=False`, once its inputs have been read."""
        self.out.mkdir(parents=True, exist_ok=True)
        if read_marker(self.out) is None:
            write_marker(self.out, self.kind)

    def record_inputs(self, **inputs) -> None:
        """Store what this run reads (JSON-able), for `check_inputs` on --resume."""
        update_marker(self.out, inputs=inputs)

    def check_inputs(self, **inputs) -> None:
        """On --resume: refuse inputs that differ from the first run's, naming the first difference.

        Each value is a dict (e.g. `dataset={"repo_id":..., "revision":..., "hash":...}`); a field the
        first run did not record (an older run) is not compared.
        """
        recorded = (read_marker(self.out) or {}).get("inputs")
        if not recorded:
            self.record_inputs(**inputs)  # a run from before inputs were recorded: pin them from now on
            return
        for name, now in inputs.items():
            then = recorded.get(name)
            if then is None:
                continue
            for key in sorted(set(now) & set(then) if isinstance(now, dict) else ()):
                if then[key] != now[key]:
                    raise ContractError(
                        f"--resume {self.out}: the {name} changed since the first run: {key} was "
                        f"{_short(then[key])}, now {_short(now[key])}; resume with the same {name}, or start "
                        "a new --out")
            if not isinstance(now, dict) and then != now:
                raise ContractError(f"--resume {self.out}: the {name} changed since the first run: was "
                                    f"{_short(then)}, now {_short(now)}")

    @contextlib.contextmanager
    def guard(self) -> Iterator["Run"]:
        """`with run.guard():` removes a folder created by this run if the body fails before any save."""
        try:
            yield self
        except BaseException:
            self.fail()
            raise


def _short(value) -> str:
    text = str(value)
    return repr(text[:12] + "…") if len(text) > 40 and " " not in text else repr(text)


def describe(folder: Path) -> str:
    marker = read_marker(folder)
    return f"made by `ldt {marker['kind']}`" if marker else "not made by ldt"


def claim(out: Path, kind: str, resume: bool, *, flag: str = "--out",
          resumable: Callable[[Path], bool] | None = None, legacy: Callable[[Path], bool] | None = None,
          create: bool = True) -> Run:
    """Claim `out` for a verb making `kind` (e.g. "train dt", "train-vae", "collect").

    `resumable(out)` tells whether the folder holds saved state to continue from; a folder of this kind
    without it (a start that died before its first save) is started afresh, with or without --resume.
    `legacy(out)` recognises this verb's run written by an ldt from before markers: it is adopted.
    `create=False` only checks: for a verb that builds its output in a temporary sibling and renames it
    into place (it writes the marker there itself, see `write_marker`), or one that reads its inputs first
    and then calls `Run.create()`, so that a bad input leaves no folder behind.
    """
    out = Path(out)
    hold(out, flag)  # one writer per folder (ldt.locks), before anything in it is judged or touched
    remove_stale_tmp_siblings(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{flag} {out}: exists and is a file, not a folder")
    existing = out.is_dir() and any(out.iterdir())
    if not existing:
        if resume:
            raise OutputFolderError(f"{flag} {out}: --resume given but there is no run to resume there")
        created = not out.exists()
        if create:
            out.mkdir(parents=True, exist_ok=True)
            write_marker(out, kind)
        return Run(out, kind, resumed=False, created=created, resumable=resumable)
    marker = read_marker(out)
    if marker is None and legacy is not None and legacy(out):
        write_marker(out, kind, adopted=True)
        marker = read_marker(out)
    if marker is None:
        raise OutputFolderError(f"{flag} {out}: already exists and was not made by ldt; refusing to write into it "
                                "(choose a new folder)")
    if marker["kind"] != kind:
        raise OutputFolderError(f"{flag} {out}: made by `ldt {marker['kind']}`, not by `ldt {kind}`; "
                                "refusing to write into it (choose a new folder)")
    tidy(out)  # our own folder: finish or drop saves that a kill interrupted, before judging its state
    has_state = resumable(out) if resumable is not None else True
    if not has_state:
        # a start that died before its first save: nothing to lose, begin again in place
        for p in out.iterdir():
            if p.name != MARKER:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        return Run(out, kind, resumed=False, created=False, resumable=resumable)
    if not resume:
        hint = "use --resume to continue it, or choose a new folder" if resumable is not None else "choose a new folder"
        raise OutputFolderError(f"{flag} {out}: already exists and holds an `ldt {kind}` output ({hint})")
    return Run(out, kind, resumed=True, created=False, saved=True, resumable=resumable)


def claim_file(path: Path, kind: str, force: bool = False, *, flag: str = "--out") -> None:
    """Refuse to overwrite a file that this verb did not write, unless `force` (e.g. `ldt eval --out F.json`).

    A file counts as ours when it is JSON whose top level has `"ldt_kind": kind`.
    """
    path = Path(path)
    hold(path, flag)  # one writer per file too (ldt.locks)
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


# ---- checked reads: a corrupt or hand-edited file is one line naming it, not a traceback ---------------


def read_json(path: Path, kind: type = dict, what: str = "JSON") -> dict | list:
    """`path` parsed as JSON whose top level is `kind`; a DataError naming the file otherwise."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: missing") from None
    except (UnicodeDecodeError, ValueError) as err:
        raise DataError(f"{path}: not valid {what} ({_first_line(err)})") from None
    if not isinstance(data, kind):
        raise DataError(f"{path}: expected a JSON {'object' if kind is dict else kind.__name__}, "
                        f"got {type(data).__name__}")
    return data


from ldt.config_types import check_config_types  # noqa: E402,F401 - re-exported: older callers import it here


def check_safetensors(path: Path) -> None:
    """Refuse a truncated or corrupt weights file with one line naming it (reads the header only)."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: missing")
    try:
        with safe_open(str(path), framework="pt") as fh:
            fh.keys()
    except (SafetensorError, OSError, ValueError) as err:
        raise DataError(f"{path}: corrupt weights file ({_first_line(err)})") from None


def load_training_state(accelerator, state_dir: Path) -> None:
    """accelerate's `load_state`, with a truncated or corrupt file refused in one line naming the folder.

    Saves are atomic now (`swap_in`), but a folder written by an older ldt may hold a half-written file.
    """
    import pickle

    from safetensors import SafetensorError

    state_dir = Path(state_dir)
    try:
        accelerator.load_state(str(state_dir))
    except (EOFError, pickle.UnpicklingError, SafetensorError, RuntimeError, OSError) as err:
        if isinstance(err, RuntimeError) and not _looks_corrupt(err):
            raise  # a real bug (e.g. a shape mismatch in our own code) keeps its traceback
        raise DataError(f"{state_dir}: unreadable training state ({_first_line(err)}); the run cannot be "
                        "resumed from it") from None


def _looks_corrupt(err: BaseException) -> bool:
    text = str(err).lower()
    return any(w in text for w in ("pytorchstreamreader", "zip archive", "central directory", "unexpected eof",
                                   "truncated", "invalid header", "corrupt"))


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__
