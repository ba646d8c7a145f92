"""The cells of `ldt benchmark` as datatrove tasks: waves by dependency depth, run on `--executor local|ray|slurm`
(local: one pool instead, ldt.benchmark.pool).

A cell is one `ldt` command (`python -m ldt ...`, one torch thread, its log in `OUT/logs/`). `execute` groups
the cells still to do into waves by dependency depth (wave 0: no unfinished dependency; wave k: a dependency
in wave k-1); a wave is one datatrove executor whose task `rank` runs the wave's cell `rank` (heaviest first),
and each wave's executor `depends=` on the previous one. With `--gpus-per-train-task N`, a wave's DT-family
training cells form an executor of their own that reserves N GPUs per task (Ray, Slurm).

The Ledger (`OUT/cells/*.json`, written by the task once its command exited 0) is the one truth of "done":
datatrove's completion markers are not consulted (every wave runs with `skip_completed=False`, and their
folders hold only this run's ranks, whose cells change between runs). A rerun after a kill therefore reruns a
cell whose task datatrove marked complete but whose record is missing, and skips a cell with a record whatever
datatrove says. A cell that fails, or whose dependency has no record, leaves `OUT/engine/failed/CELL.json`
and the task still completes, so the other cells of its wave and the later waves run; the command then fails
with one line naming the failed cell and its log. A cell's CPU-seconds are those of every attempt at it: a
running attempt's are sampled to `OUT/engine/attempts/CELL.json`, so one killed with the whole study (no exit
status, no rusage) counts when a rerun finishes the cell.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from datatrove.pipeline.base import PipelineStep

from ldt.core.atomic import atomic_write_text
from ldt.benchmark.attempts import attempt, earlier_attempts
from ldt.engine import EngineOptions, make_executor
from ldt.core.errors import LdtError, UsageError
from ldt.core.filenames import slug

# the transformer trainers on accelerate (`ldt train MODEL`), where a GPU per task pays (`--gpus-per-train-task`);
# not d3rlpy's DT (ldt.models.peers builds d3rlpy's models on the CPU)
DT_FAMILY_MODELS = ("dt", "reinformer", "bc")
SAVE_EVERY_S = 60.0  # how often `execute` calls its `on_done` while a wave runs (and once after each wave)


class CellError(LdtError):
    """A benchmark cell failed (its message names the cell and its log), or its task did not complete."""


@dataclass
class Cell:
    id: str                      # e.g. "train/dt/seed0" (also its record and log file names)
    argv: list[str]              # the ldt command
    deps: tuple[str, ...] = ()
    weight: float = 1.0
    output: Path | None = None   # a folder this cell writes (resumed by --resume, or removed before a rerun)
    resume_flag: bool = False    # rerun with --resume when `output` exists


def cell_slug(text: str) -> str:
    """A cell id or policy spec as a file name (ldt.core.filenames.slug, keeping the `=` and `%` of cell ids)."""
    return slug(text, keep="-_.=%")


def _file_name(cell_id: str) -> str:
    return cell_slug(cell_id.replace("/", "__"))


def log_path(out: Path, cell_id: str) -> Path:
    return Path(out) / "logs" / f"{_file_name(cell_id)}.log"


class Ledger:
    """OUT/cells/*.json: the finished cells (wall and CPU seconds each), the truth of what a rerun skips."""

    def __init__(self, out: Path):
        self.dir = Path(out) / "cells"
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, cell_id: str) -> Path:
        return self.dir / f"{_file_name(cell_id)}.json"

    def done(self, cell_id: str) -> bool:
        return self.path(cell_id).is_file()

    def record(self, cell: Cell, seconds: float, cpu_seconds: float, earlier: tuple[float, ...] = ()) -> None:
        """`cpu_seconds`: the attempt that finished; `earlier`: those killed or failed before it (a resumed
        cell's cost is all of them: the record's cpu_seconds is their sum)."""
        rec = {"cell": cell.id, "argv": cell.argv, "seconds": round(seconds, 1),
               "cpu_seconds": round(cpu_seconds + sum(earlier), 2), "host": socket.gethostname()}
        if earlier:
            rec["earlier_attempts_cpu_seconds"] = [round(x, 2) for x in earlier]
        atomic_write_text(self.path(cell.id), json.dumps(rec, indent=2) + "\n")

    def records(self) -> dict[str, dict]:
        return {(rec := json.loads(p.read_text()))["cell"]: rec for p in sorted(self.dir.glob("*.json"))}

    def seconds(self) -> dict[str, float]:
        return {cell: float(rec["seconds"]) for cell, rec in self.records().items()}

    def cpu_seconds(self) -> dict[str, float]:
        """CPU-seconds (user + sys of the cell's process tree) of the cells recorded with them."""
        return {cell: float(rec["cpu_seconds"]) for cell, rec in self.records().items() if "cpu_seconds" in rec}


def _attempts_path(out: Path, cell_id: str) -> Path:
    return Path(out) / "engine" / "attempts" / f"{_file_name(cell_id)}.json"


def _failure_path(out: Path, cell_id: str) -> Path:
    return Path(out) / "engine" / "failed" / f"{_file_name(cell_id)}.json"


def _failure(out: Path, cell_id: str) -> dict | None:
    path = _failure_path(out, cell_id)
    return json.loads(path.read_text()) if path.is_file() else None


def _run_cell(cell: Cell, out: Path) -> tuple[int, float, float, list[float]]:
    """Run one cell as `python -m ldt ...` with one torch thread; (exit code, wall seconds, CPU-seconds, the
    CPU-seconds of earlier attempts that were killed or failed before this one resumed).

    The CPU-seconds are the child's own rusage (`os.wait4` on its pid: it and the processes it waited for),
    so cells running in parallel in one task process never mix.
    """
    import shutil

    argv = list(cell.argv)
    if cell.output is not None and cell.output.is_dir() and not any(cell.output.iterdir()):
        cell.output.rmdir()  # killed between its mkdir and its first file: nothing to resume
    if cell.output is not None and cell.output.exists():
        if cell.resume_flag:
            argv.append("--resume")
        else:  # a cell that died half-way: it cannot resume, start it again in its own folder
            shutil.rmtree(cell.output) if cell.output.is_dir() else cell.output.unlink()
    log = log_path(out, cell.id)
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "TQDM_MININTERVAL": "30"}
    t0, proc = time.perf_counter(), None
    sampled = attempt(_attempts_path(out, cell.id), lambda: proc.pid if proc else None)
    with open(log, "a") as fh, sampled as earlier:
        fh.write(f"$ ldt {' '.join(argv)}\n")
        fh.flush()
        proc = subprocess.Popen([sys.executable, "-m", "ldt", *argv], stdout=fh, stderr=subprocess.STDOUT, env=env)
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        except BaseException:  # interrupted: the cell must not outlive its task
            proc.kill()
            proc.wait()
            raise
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait for it again
    return proc.returncode, time.perf_counter() - t0, usage.ru_utime + usage.ru_stime, earlier


def run_one(cell: Cell, out: Path, pool: frozenset[str] = frozenset()) -> None:
    """What task `rank` does for its cell: skip it when recorded, refuse it when a dependency is not, else run it;
    in a pool (ldt.benchmark.pool), first wait for the dependencies among `pool`'s cells.

    A failure is recorded, not raised: the task completes, so datatrove goes on with the other cells.
    """
    ledger, failed, attempts = Ledger(out), _failure_path(out, cell.id), _attempts_path(out, cell.id)
    if ledger.done(cell.id):
        return
    if pool:
        from ldt.benchmark.pool import wait_for

        wait_for(cell, ledger, lambda d: _failure(out, d), pool)
    missing = [d for d in cell.deps if not ledger.done(d)]
    if missing:
        atomic_write_text(failed, json.dumps({"cell": cell.id, "blocked_by": missing}) + "\n")
        return
    print(f"[benchmark] {cell.id}: ldt {' '.join(cell.argv)}", flush=True)
    try:
        rc, seconds, cpu, earlier = _run_cell(cell, out)
    except OSError as err:  # the cell could not start (its log folder, the interpreter): that cell fails
        rc, seconds, cpu, earlier = -1, 0.0, 0.0, earlier_attempts(attempts)
        print(f"[benchmark] {cell.id}: could not start: {err}", flush=True)
    if rc == 0:
        ledger.record(cell, seconds, cpu, earlier)
        failed.unlink(missing_ok=True)
        attempts.unlink(missing_ok=True)
    else:
        # a failed attempt's CPU is known exactly: counted when a rerun finishes the cell
        atomic_write_text(attempts, json.dumps({"earlier": [*earlier, *([round(cpu, 2)] if cpu else [])]}) + "\n")
        atomic_write_text(failed, json.dumps({"cell": cell.id, "exit": rc, "log": str(log_path(out, cell.id))}) + "\n")


class CellStep(PipelineStep):
    """The datatrove step of one wave: task `rank` runs the wave's cell `rank`."""

    name = "ldt benchmark cell"
    type = "ldt"

    def __init__(self, cells: list[Cell], out: str, pool: bool = False):
        super().__init__()
        self.cells, self.out = cells, out
        self.pool = frozenset(c.id for c in cells) if pool else frozenset()

    def run(self, data=None, rank: int = 0, world_size: int = 1):
        from datatrove.utils.logging import logger

        cell = self.cells[rank]
        logger.info(f"ldt benchmark cell {cell.id} runs on host {socket.gethostname()} pid {os.getpid()}")
        with self.track_time(unit="cell"):
            run_one(cell, Path(self.out), self.pool)
        return None


def waves(cells: list[Cell], ledger: Ledger) -> list[list[Cell]]:
    """The cells not recorded yet, by dependency depth among them; heaviest first within a wave."""
    todo = {c.id: c for c in cells if not ledger.done(c.id)}
    depth: dict[str, int] = {}

    def depth_of(cid: str, seen: tuple[str, ...] = ()) -> int:
        if cid in seen:
            raise UsageError(f"benchmark cells depend on each other in a cycle: {' -> '.join((*seen, cid))}")
        if cid not in depth:
            deps = [d for d in todo[cid].deps if d in todo]
            depth[cid] = 1 + max(depth_of(d, (*seen, cid)) for d in deps) if deps else 0
        return depth[cid]

    out: list[list[Cell]] = [[] for _ in range(1 + max(map(depth_of, todo), default=-1))]
    for c in todo.values():
        out[depth[c.id]].append(c)
    return [sorted(w, key=lambda c: -c.weight) for w in out]


def task_gpus(cell: Cell, opts: EngineOptions) -> int:
    """GPUs one cell's task reserves: `--gpus-per-train-task` for a DT-family training cell, else --gpus-per-task."""
    if opts.gpus_per_train_task and cell.argv[:1] == ["train"] and cell.argv[1:2] and \
            cell.argv[1] in DT_FAMILY_MODELS:
        return opts.gpus_per_train_task
    return opts.gpus_per_task


def _groups(wave: list[Cell], opts: EngineOptions) -> list[tuple[int, list[Cell]]]:
    """A wave's cells by the GPUs their tasks reserve (GPU tasks first: they are the long ones)."""
    by: dict[int, list[Cell]] = {}
    for c in wave:
        by.setdefault(task_gpus(c, opts), []).append(c)
    return sorted(by.items(), key=lambda kv: -kv[0])


def _executors(cells: list[Cell], out: Path, ledger: Ledger, opts: EngineOptions,
               costs: dict[str, float] | None = None) -> list[tuple[list[Cell], object, Path]]:
    """One datatrove executor per wave (and GPU group), each `depends=` on the one before it; with its logs.
    Local: one executor, its ranks in a list schedule's order (ldt.benchmark.pool), no wave waiting for another."""
    root = opts.logging_dir or Path(out) / "engine"
    chain: list[tuple[list[Cell], object, Path]] = []
    if opts.executor == "local":
        from ldt.benchmark.pool import pool_order

        group = pool_order([c for c in cells if not ledger.done(c.id)], opts.workers, costs)
        if not group:
            return []
        logs = root / f"pool-{hashlib.sha1(chr(10).join(c.id for c in group).encode()).hexdigest()[:8]}"
        return [(group, make_executor(opts, [CellStep(group, str(out), pool=True)], len(group), logs,
                                      "ldt-bench-pool", skip_completed=False), logs)]
    for k, wave in enumerate(waves(cells, ledger)):
        for gpus, group in _groups(wave, opts):
            # a folder per set of cells: its ranks (and datatrove's markers) belong to exactly these cells
            key = hashlib.sha1("\n".join(c.id for c in group).encode()).hexdigest()[:8]
            tag = f"w{k:02d}" + (f"-gpu{gpus}" if gpus else "")
            logs = root / f"wave-{tag}-{key}"
            ex = make_executor(replace(opts, gpus_per_task=gpus), [CellStep(group, str(out))], len(group),
                               logs, f"ldt-bench-{tag}",
                               depends=chain[-1][1] if chain else None, skip_completed=False,
                               run_on_dependency_fail=True)
            chain.append((group, ex, logs))
    return chain


def _clear_markers(chain: list[tuple[list[Cell], object, Path]]) -> None:
    """Drop datatrove's completion markers of an earlier run: the ledger decides what is done."""
    import shutil

    for _, _, logs in chain:
        shutil.rmtree(logs / "completions", ignore_errors=True)


def execute(cells: list[Cell], out: Path, ledger: Ledger, engine: EngineOptions | None = None,
            on_done=None, costs: dict[str, float] | None = None) -> list[str] | None:
    """Run the cells the ledger has not recorded on datatrove, a wave at a time; the failed cells' ids (a cell
    whose dependency failed among them), or None when they were submitted to Slurm (a rerun collects them)."""
    opts, out = engine or EngineOptions(), Path(out)
    todo = [c for c in cells if not ledger.done(c.id)]
    for c in cells:
        if not any(c is t for t in todo):
            print(f"[benchmark] {c.id}: done in an earlier run, skipped", flush=True)
    if opts.executor == "slurm":
        return _submit_slurm(cells, todo, out, ledger, opts)
    for c in todo:  # an earlier run's failures are tried again
        _failure_path(out, c.id).unlink(missing_ok=True)
    chain = _executors(cells, out, ledger, opts, costs)
    _clear_markers(chain)
    for k, (group, ex, logs) in enumerate(chain):
        what = ("one pool" if opts.executor == "local" else f"wave {k + 1} of {len(chain)}")
        print(f"[benchmark] {what}: {len(group)} cell(s) on {opts.executor} ({min(opts.workers, len(group))} at "
              f"once{', each once what it reads is done' if opts.executor == 'local' else ''}; logs: {logs})",
              flush=True)
        with _every(SAVE_EVERY_S, on_done):  # the caller's bookkeeping (benchmark.json's wall) outlives a kill
            ex.run()
        _check_finished(group, out, ledger, logs)
        _report(group, out, ledger)
        if on_done is not None:
            on_done()
    return [c.id for c in todo if _failure(out, c.id) is not None]


@contextmanager
def _every(seconds: float, fn) -> Iterator[None]:
    """Call `fn` every `seconds` in a thread while the body runs (nothing when `fn` is None)."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(seconds):
            fn()

    thread = threading.Thread(target=loop, daemon=True) if fn is not None else None
    if thread is not None:
        thread.start()
    try:
        yield
    finally:
        stop.set()
        if thread is not None:
            thread.join()


def _check_finished(group: list[Cell], out: Path, ledger: Ledger, logging_dir: Path) -> None:
    """Every cell of a finished wave has a record or a failure; a task that died (a lost node) has neither."""
    lost = [c.id for c in group if not ledger.done(c.id) and _failure(out, c.id) is None]
    if lost:
        raise CellError(f"the task(s) of cell(s) {', '.join(lost)} did not complete (see {logging_dir / 'logs'}); "
                        "rerun the same command: recorded cells are kept")


def _report(group: list[Cell], out: Path, ledger: Ledger) -> None:
    for c in group:
        if ledger.done(c.id):
            rec = json.loads(ledger.path(c.id).read_text())
            print(f"[benchmark] {c.id}: finished in {rec['seconds'] / 60:.1f} min "
                  f"({rec.get('cpu_seconds', 0):.1f} CPU-s)", flush=True)
            continue
        fail = _failure(out, c.id) or {}
        if "blocked_by" in fail:
            print(f"[benchmark] {c.id}: not run, {', '.join(fail['blocked_by'])} has no record", flush=True)
        else:
            print(f"[benchmark] {c.id}: FAILED (exit {fail.get('exit')}); see {fail.get('log')}", flush=True)


def check_failed(out: Path, failed: list[str]) -> None:
    """Fail the command, in one line, when cells failed (after every independent cell has run)."""
    if failed:
        raise failure_error(out, failed)


def _first_error(log: str | Path) -> str:
    """`: <the error line>` of a failed cell's log (ldt's one-line error, else a traceback's last line), or ''."""
    try:
        lines = [x.strip() for x in Path(log).read_text(errors="replace").splitlines()[-400:] if x.strip()]
    except OSError:
        return ""
    errors = [x for x in lines if x.startswith("ldt ") and ": error: " in x]
    if not errors and any(x.startswith("Traceback") for x in lines):
        errors = [lines[-1]]
    return f": {errors[-1][:240]}" if errors else ""


def failure_error(out: Path, failed: list[str]) -> CellError:
    """One line for the failed cells: the ones that failed themselves, with their logs, then their dependents."""
    recs = [_failure(out, cid) or {"cell": cid, "blocked_by": []} for cid in failed]
    roots = [f"{r['cell']} (exit {r.get('exit')}{_first_error(r['log'])}; see {r['log']})" for r in recs
             if "blocked_by" not in r]
    blocked = [r["cell"] for r in recs if "blocked_by" in r]
    if not roots:
        deps = sorted({d for r in recs for d in r.get("blocked_by", [])})
        return CellError(f"{len(blocked)} cell(s) did not run ({', '.join(blocked)}): {', '.join(deps)} not recorded")
    msg = f"cell {roots[0]} failed" if len(roots) == 1 else f"{len(roots)} cells failed: {', '.join(roots)}"
    if blocked:
        msg += f"; {len(blocked)} cell(s) that depend on it did not run: {', '.join(blocked)}"
    return CellError(msg)


# ---- Slurm: every wave submitted at once, each array `afterany` the previous one (the ledger gates deps) ----
def _submit_slurm(cells: list[Cell], todo: list[Cell], out: Path, ledger: Ledger, opts: EngineOptions) -> list | None:
    _refuse_live_jobs(out)
    if not todo:
        return []
    earlier = [c.id for c in todo if _failure(out, c.id) is not None]
    if earlier:
        print(f"[benchmark] the earlier Slurm run left: {failure_error(out, earlier)}; resubmitting", flush=True)
    for c in todo:
        _failure_path(out, c.id).unlink(missing_ok=True)
    chain = _executors(cells, out, ledger, opts)
    _clear_markers(chain)
    for _, ex, _ in chain:
        ex.run()  # sbatch: the array of this wave, `--dependency=afterany:` the previous wave's array
    jobs = [ex.job_id for _, ex, _ in chain]
    atomic_write_text(out / "engine" / "slurm.json", json.dumps({"jobs": jobs, "cells": [c.id for c in todo]},
                                                                indent=2) + "\n")
    print(f"[benchmark] submitted {len(todo)} cell(s) to Slurm as {len(chain)} job array(s) "
          f"{', '.join(map(str, jobs))} (logs: {out / 'engine'}); rerun the same command once they are done: it "
          "skips the recorded cells, submits the rest and writes results.md", flush=True)
    return None


def _refuse_live_jobs(out: Path) -> None:
    """A rerun must not submit the cells again while an earlier submission still runs them."""
    path = out / "engine" / "slurm.json"
    if not path.is_file():
        return
    jobs = [str(j) for j in json.loads(path.read_text())["jobs"] if j not in (None, -1, "-1")]
    if not jobs:
        return
    res = subprocess.run(["squeue", "-h", "-o", "%i", "-j", ",".join(jobs)], capture_output=True, text=True)
    live = sorted({j.split("_")[0] for j in res.stdout.split()}) if res.returncode == 0 else []
    if live:
        raise UsageError(f"{out}: Slurm job(s) {', '.join(live)} of an earlier submission are still queued or "
                         "running; rerun once they are done (or scancel them)")


# ---- the command's options -----------------------------------------------------------------------------
def add_arguments(parser) -> None:
    """`--executor local|ray|slurm` and the engine's options for `ldt benchmark` (its cells are the tasks)."""
    from ldt.engine import add_engine_arguments

    group = add_engine_arguments(parser, tasks=False, logging_default="OUT/engine")
    group.add_argument("--gpus-per-train-task", type=int, default=0,
                       help="GPUs reserved per DT-family training cell (ray, slurm); other cells get --gpus-per-task")


def engine_options(args, workers: int) -> EngineOptions:
    """The engine options of `ldt benchmark`: `workers` cells at once."""
    import argparse

    from ldt.engine import engine_options as base

    if args.gpus_per_train_task < 0:
        raise UsageError(f"--gpus-per-train-task must be 0 or more, got {args.gpus_per_train_task}")
    opts = base(argparse.Namespace(**{**vars(args), "tasks": None, "workers": workers}))
    return replace(opts, gpus_per_train_task=args.gpus_per_train_task)
