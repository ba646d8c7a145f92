"""File names: the ones every run folder shares, and names made from free text (a policy spec, a method, a cell id)."""

from __future__ import annotations

# a trainer's resumable state inside its --out (optimiser, RNG, step, its config.json): what --resume reads
STATE_DIR = "training_state"


def slug(text: str, keep: str = "-_.") -> str:
    """`text` with every character that is not alphanumeric or in `keep` replaced by `_`, trimmed of `_`.

    reproduce's eval rows keep "-_." (`pursuit:skill=1` -> `pursuit_skill_1`); the benchmark's cells also
    keep "=%" in their ids."""
    return "".join(c if c.isalnum() or c in keep else "_" for c in text).strip("_")


__all__ = ["slug", "STATE_DIR"]
