"""Log-spaced snapshots of a training run: complete checkpoint folders at chosen update counts.

A run trained with `snapshots = N` keeps, beside its last checkpoint, `OUT/snapshots/step-0001250/` ... at N
update counts spaced by factors of two and ending at the last step (steps/2^(N-1), ..., steps/2, steps), so a
learning curve can be read and a checkpoint chosen on validation seeds (`ldt select-checkpoint`) without
training twice. Each snapshot is a copy of the checkpoint's files (weights, config.json, card) — not of the
training state, which only `--resume` needs — and is itself a checkpoint `ldt eval` loads.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

from ldt.data.contracts import ContractError

DIR = "snapshots"


def snapshot_steps(steps: int, n: int) -> list[int]:
    """The update counts of `n` snapshots of a `steps`-long run, ascending, distinct, ending at `steps`."""
    if n <= 0:
        return []
    return sorted({max(1, math.ceil(steps / 2 ** k)) for k in range(n)})


def snapshot_path(out: Path, step: int) -> Path:
    return Path(out) / DIR / f"step-{step:07d}"


def take_snapshot(out: Path, step: int) -> Path:
    """Copy the checkpoint files at the top of `out` into its step-`step` snapshot (atomically; idempotent)."""
    return copy_snapshot(out, out, step)


def copy_snapshot(src: Path, out: Path, step: int) -> Path:
    """Copy the checkpoint files at the top of `src` into `out`'s step-`step` snapshot (atomically; idempotent)."""
    src, dest = Path(src), snapshot_path(out, step)
    if dest.is_dir():
        return dest
    files = [p for p in src.iterdir() if p.is_file() and not p.name.startswith(".")]
    if not any(p.name == "config.json" for p in files):
        raise ContractError(f"{src}: no config.json to snapshot at step {step}")
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)  # a copy a kill cut short
    tmp.mkdir(parents=True)
    for p in files:
        shutil.copy2(p, tmp / p.name)
    tmp.rename(dest)  # a kill leaves either no snapshot or a whole one
    return dest


def list_snapshots(out: Path) -> list[tuple[int, Path]]:
    """(step, folder) of every finished snapshot of the run `out`, by step."""
    root = Path(out) / DIR
    found = []
    for p in sorted(root.glob("step-*")) if root.is_dir() else []:
        if p.is_dir() and not p.name.endswith(".tmp") and (p / "config.json").is_file():
            found.append((int(p.name.split("-")[1]), p))
    return found


__all__ = ["snapshot_steps", "snapshot_path", "take_snapshot", "copy_snapshot", "list_snapshots", "DIR"]
