"""Run folders: every verb owns its --out. Create / refuse / resume, cleanup of a failed start.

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
differ, naming what changed. The saves themselves are atomic (ldt/core/atomic.py); checked reads of what a run
saved are in ldt/core/checked_reads.py.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from ldt.core.atomic import atomic_write_text, remove_stale_tmp_siblings, tidy
from ldt.core.errors import ContractError, OutputFolderError
from ldt.core.locks import hold
from ldt.version import __version__

MARKER = ".ldt_run.json"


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
    data = {"kind": kind, "ldt_version": __version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra}
    atomic_write_text(Path(folder) / MARKER, json.dumps(data, indent=2) + "\n")


def update_marker(folder: Path, **fields) -> None:
    """Add fields to an existing marker (e.g. the inputs of the first run)."""
    data = read_marker(folder) or {}
    data.update(fields)
    atomic_write_text(Path(folder) / MARKER, json.dumps(data, indent=2) + "\n")


def refuse_existing(out: Path, flag: str = "--out") -> None:
    """For verbs that only ever write a new folder (relabel, merge, split): a killed run's temporary siblings
    are removed, an existing `out` is refused before any work starts."""
    out = Path(out)
    hold(out, flag)  # one writer per folder (ldt.core.locks): a second process on this --out is refused here
    remove_stale_tmp_siblings(out)
    if out.exists():
        raise OutputFolderError(f"{flag} {out}: already exists; choose a new folder")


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
    hold(out, flag)  # one writer per folder (ldt.core.locks), before anything in it is judged or touched
    remove_stale_tmp_siblings(out)
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{flag} {out}: exists and is a file, not a folder")
    # a kill while the marker was being written leaves only its temporary file: not a foreign folder, and a start
    # that died there has nothing to resume (so it begins again, with or without --resume)
    died_unmarked = out.is_dir() and bool(remove_stale_tmp_siblings(out / MARKER))
    existing = out.is_dir() and any(out.iterdir())
    if not existing:
        if resume and not died_unmarked:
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
    hold(path, flag)  # one writer per file too (ldt.core.locks)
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
