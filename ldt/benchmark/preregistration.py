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
    latent_sha256: str | None = None  # the registered data's content hash (OUT/data_hash.json's "latent"), if given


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
    latent = table.get("latent_sha256")
    if latent is not None and not (isinstance(latent, str) and re.fullmatch(r"[0-9a-f]{64}", latent)):
        raise ConfigError(f"{path}: latent_sha256: expected 64 hex digits (OUT/data_hash.json's latent), got {latent!r}")
    return Preregistration(Path(path), hashlib.sha256(text.encode()).hexdigest(), table["test_seed"],
                           table["test_episodes"], table["val_episodes"], tuple(contrasts), latent)


def check_registered_data(reg: Preregistration, latent_sha256: str) -> None:
    """The study's data (OUT/data_hash.json) must be the registered one where the preregistration names it."""
    if reg.latent_sha256 and reg.latent_sha256 != latent_sha256:
        raise ConfigError(f"{reg.path}: registers latent_sha256 {reg.latent_sha256[:12]}…, but the study's data is "
                          f"{latent_sha256[:12]}…; run it on the registered data (--dataset)")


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


def pin(out: Path, reg: Preregistration, cells_done: int, preset_sha256: str | None = None) -> dict:
    """OUT/preregistration.json, written the first time (with the cells that had run before it, and the study's
    settings: StudyPreset.settings_sha256, what its file sets); the standing of the contrasts now: {"confirmatory": bool, "why": str}. A record
    from before settings were pinned gets them on its next run (`preset_pinned_late`)."""
    path = Path(out) / RECORD
    if not path.is_file():
        path.write_text(json.dumps({"file": str(reg.path), "sha256": reg.sha256, "cells_done_before": cells_done,
                                    "preset_sha256": preset_sha256}, indent=2) + "\n")
    rec = json.loads(path.read_text())
    if preset_sha256 and not rec.get("preset_sha256"):
        rec.update(preset_sha256=preset_sha256, preset_pinned_late=True)
        path.write_text(json.dumps(rec, indent=2) + "\n")
    if rec["cells_done_before"]:
        return {"confirmatory": False, "why": f"registered after {rec['cells_done_before']} cells had run"}
    if rec["sha256"] != reg.sha256:
        return {"confirmatory": False, "why": f"{reg.path.name} changed after the first cell ran (sha256 "
                                              f"{rec['sha256'][:12]}… then, {reg.sha256[:12]}… now)"}
    if preset_sha256 and rec["preset_sha256"] != preset_sha256:
        return {"confirmatory": False, "why": f"the study's settings changed after the first cell ran (sha256 "
                                              f"{rec['preset_sha256'][:12]}… then, {preset_sha256[:12]}… now)"}
    return {"confirmatory": True, "why": f"registered before any cell ran (sha256 {reg.sha256[:12]}…)"}


__all__ = ["BEST", "Preregistration", "load_preregistration", "check_study", "pin", "check_registered_data"]
