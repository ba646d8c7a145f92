"""OUT/benchmark.json of `ldt benchmark`: the settings a resume must repeat, and the wall time of every run of it."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ldt.core.errors import UsageError
from ldt.core.runs import atomic_write_text, claim

MARKER_KIND = "benchmark"


def open_benchmark(out: Path, settings: dict):
    """Claim `out` for this benchmark (a folder holding another command's, or other settings, is refused) and
    return `save_wall()`, which adds this run's wall time to the total recorded there."""
    claim(out, MARKER_KIND, resume=(out / "benchmark.json").is_file(),
          resumable=lambda d: (d / "benchmark.json").is_file())
    path = out / "benchmark.json"
    state = json.loads(path.read_text()) if path.is_file() else {"settings": settings, "wall_s": 0.0}
    if state["settings"] != settings:
        raise UsageError(f"{out} holds a benchmark with other settings ({state['settings']}); "
                         "use the same command to resume it, or another --out")
    t0, before = time.perf_counter(), float(state["wall_s"])

    def save_wall() -> float:
        state["wall_s"] = before + time.perf_counter() - t0
        atomic_write_text(path, json.dumps(state, indent=2) + "\n")
        return state["wall_s"]

    save_wall()
    return save_wall


__all__ = ["open_benchmark", "MARKER_KIND"]
