"""A study's pre-registration: the contrasts it sets out to confirm, on which test draw, fixed before its cells run.

`experiments/<study>/preregistration.md` is prose for people (why each choice, the decision rule) with one
fenced ```toml block that ldt reads:

    test_seed = 2026122201     # the fresh draw's seed base (the study's preset must name the same)
    test_episodes = 100        # test tracks per training seed
    val_episodes = 10          # validation episodes per snapshot
    [[contrast]]
    name = "DT − BC"           # a row minus a row of the study, or minus "best-behaviour"
    a = "dt"
    b = "bc"

The first time a study runs, OUT/preregistration.json records the file's sha256 and how many cells had already
run. Its results then report those contrasts only as confirmatory: Holm-corrected two-level CIs on that draw
(ldt.benchmark.contrasts). Every other comparison in results.md is labelled exploratory, and so is every contrast
if the file changed after the first cell ran or was written after cells had run.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ldt.core.errors import ConfigError

BEST = "best-behaviour"
RECORD = "preregistration.json"
_BLOCK = re.compile(r"```toml\n(.*?)```", re.S)


@dataclass(frozen=True)
class Preregistration:
    path: Path
    sha256: str
    test_seed: int
    test_episodes: int
    val_episodes: int
    contrasts: tuple[tuple[str, str, str], ...]  # (name, a, b)


def load_preregistration(path: Path) -> Preregistration:
    """The file's one ```toml block; any problem is one ConfigError naming the file and the key."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the preregistration ({err})") from None
    blocks = _BLOCK.findall(text)
    if len(blocks) != 1:
        raise ConfigError(f"{path}: expected one ```toml block (the registered values), found {len(blocks)}")
    try:
        table = tomllib.loads(blocks[0])
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: its ```toml block is not TOML ({err})") from None
    for key in ("test_seed", "test_episodes", "val_episodes"):
        if not isinstance(table.get(key), int) or isinstance(table.get(key), bool) or table[key] < 1:
            raise ConfigError(f"{path}: {key}: expected a positive integer, got {table.get(key)!r}")
    contrasts = []
    for i, c in enumerate(table.get("contrast") or []):
        if not all(isinstance(c.get(k), str) and c[k] for k in ("name", "a", "b")):
            raise ConfigError(f"{path}: contrast[{i}]: needs name, a and b (strings)")
        contrasts.append((c["name"], c["a"], c["b"]))
    if not contrasts:
        raise ConfigError(f"{path}: no [[contrast]]: a preregistration names what it sets out to confirm")
    return Preregistration(Path(path), hashlib.sha256(text.encode()).hexdigest(), table["test_seed"],
                           table["test_episodes"], table["val_episodes"], tuple(contrasts))


def check_study(reg: Preregistration, study) -> None:
    """The study's preset must run what was registered: its draw, its counts, and every row a contrast names."""
    for key in ("test_seed", "test_episodes", "val_episodes"):
        if getattr(study, key) != getattr(reg, key):
            raise ConfigError(f"{reg.path}: registers {key} = {getattr(reg, key)}, but the study's preset has "
                              f"{getattr(study, key)}; change the preset, or register anew before any cell runs")
    rows = {m.name for m in study.methods}
    for name, a, b in reg.contrasts:
        for side in (a, b):
            if side not in rows and side != BEST:
                raise ConfigError(f"{reg.path}: contrast {name!r}: {side!r} is not a row of the study "
                                  f"({', '.join(sorted(rows))}) nor {BEST!r}")


def pin(out: Path, reg: Preregistration, cells_done: int) -> dict:
    """OUT/preregistration.json, written the first time (with the cells that had run before it); the standing of
    the contrasts now: {"confirmatory": bool, "why": str}."""
    path = Path(out) / RECORD
    if not path.is_file():
        path.write_text(json.dumps({"file": str(reg.path), "sha256": reg.sha256, "cells_done_before": cells_done},
                                   indent=2) + "\n")
    rec = json.loads(path.read_text())
    if rec["cells_done_before"]:
        return {"confirmatory": False, "why": f"registered after {rec['cells_done_before']} cells had run"}
    if rec["sha256"] != reg.sha256:
        return {"confirmatory": False, "why": f"{reg.path.name} changed after the first cell ran (sha256 "
                                              f"{rec['sha256'][:12]}… then, {reg.sha256[:12]}… now)"}
    return {"confirmatory": True, "why": f"registered before any cell ran (sha256 {reg.sha256[:12]}…)"}


__all__ = ["BEST", "Preregistration", "load_preregistration", "check_study", "pin"]
