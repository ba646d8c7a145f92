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
import sys
from pathlib import Path

from ldt.data.contracts import ContractError

DIR = "snapshots"


def snapshot_steps(steps: int, n: int) -> list[int]:
    """The update counts of `n` snapshots of a `steps`-long run, ascending, distinct, ending at `steps`.

    A run has at most `max_snapshots(steps)` distinct ones (halving reaches step 1): a larger `n` gives those,
    computed in microseconds whatever `n` is (`--snapshots 1000000000` used to hang on 2**k of huge k)."""
    if n <= 0:
        return []
    return sorted({max(1, math.ceil(steps / 2 ** k)) for k in range(min(n, max_snapshots(steps)))})


def max_snapshots(steps: int) -> int:
    """How many distinct log-spaced snapshots a `steps`-long run has: steps, steps/2, ..., 1."""
    return max(1, int(steps)).bit_length() + 1 if steps > 1 else 1


def clip_snapshots(steps: int, n: int, flag: str = "--snapshots") -> int:
    """`n`, or the most a `steps`-long run has, with a one-line note when it had to be lowered."""
    most = len(snapshot_steps(steps, max_snapshots(steps)))
    if n > most:
        print(f"note: {flag} {n}: a {steps}-step run has {most} distinct log-spaced snapshots; keeping {most}",
              file=sys.stderr)
        return most
    return n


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


__all__ = ["snapshot_steps", "max_snapshots", "clip_snapshots", "snapshot_path", "take_snapshot", "copy_snapshot", "list_snapshots", "DIR"]
