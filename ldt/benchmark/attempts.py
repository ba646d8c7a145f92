"""A benchmark cell's CPU-seconds over all its attempts (ldt.benchmark.cells).

A study is stopped by killing its process group: the attempt then leaves no exit status and no rusage. So while
a cell runs, its process tree's CPU-seconds are sampled every ATTEMPT_POLL_S to OUT/engine/attempts/CELL.json;
the run that finishes the cell adds them (and those of attempts that failed) to its record.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ldt.core.atomic import atomic_write_text

ATTEMPT_POLL_S = 30.0  # how often a running cell's CPU-seconds are saved (a kill loses at most this much)


def _tree_cpu(pid: int) -> float:
    """user + sys CPU-seconds of a live process and its children so far (0 once it is gone)."""
    import psutil

    try:
        procs = [psutil.Process(pid)]
        procs += procs[0].children(recursive=True)
    except psutil.Error:
        return 0.0
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system + t.children_user + t.children_system
        except psutil.Error:
            pass
    return total


def earlier_attempts(path: Path) -> list[float]:
    """CPU-seconds of the attempts at a cell so far (its file `path`): those that ended, and the last sample of
    one that was killed."""
    saved = json.loads(path.read_text()) if path.is_file() else {}
    return [*saved.get("earlier", []), *([saved["current"]] if saved.get("current") else [])]


@contextmanager
def attempt(path: Path, pid_of) -> Iterator[list[float]]:
    """`path` (OUT/engine/attempts/CELL.json): the CPU-seconds of this attempt, sampled every ATTEMPT_POLL_S while it
    runs, so an attempt killed with the whole study (no exit status, no rusage) still counts when the cell
    resumes; yields the earlier attempts' CPU-seconds."""
    earlier = earlier_attempts(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(ATTEMPT_POLL_S):
            if (pid := pid_of()) is not None and (cpu := _tree_cpu(pid)) > 0:
                atomic_write_text(path, json.dumps({"earlier": earlier, "current": round(cpu, 2)}) + "\n")

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield earlier
    finally:
        stop.set()
        thread.join()


__all__ = ["attempt", "earlier_attempts", "ATTEMPT_POLL_S"]
