"""A study's imagined-data rows: one world model over the study's latent data, dreams from a row's chosen checkpoint,
and rows that train on real + imagined windows (`ldt train --imagined`), planned as cells like every other row.

    world_model_flags = ["--preset", "cpu", "--steps", "12000", "--lr-final", "0.1"]
    [[imaginations]]
    name = "top10"                     # OUT/imagined/top10
    policy = "bc-10%"                  # the row whose seed-0 chosen checkpoint drives the dreams
    flags = ["--top-percent", "10", "--segments", "1024", "--horizon", "50"]
    [[methods]]
    name = "bc-10%+img"
    model = "bc"
    imagined = "top10"                 # trains with --imagined OUT/imagined/top10 --imagined-fraction 0.25

Cells: `world` (`ldt train-world-model`, resumable) with the data preparation, then `imagine/NAME` once the dreaming
row's seed 0 has chosen its checkpoint (and target), in the chunk of the first row that learns from it. The world
model holds out whole episodes and the dreams start only in its training episodes, so no test or validation track
is read: the imagined rows are chosen and tested like every other row.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ldt.core.errors import ConfigError

WORLD = "world"  # the world-model cell's id


@dataclass(frozen=True)
class StudyImagination:
    """One imagined dataset: `ldt imagine --world-model OUT/world --policy <row seed 0>/selected FLAGS`."""

    name: str
    policy: str                   # a row of the study (full size) whose seed-0 chosen checkpoint dreams
    flags: tuple[str, ...] = ()   # `ldt imagine`'s own: --top-percent, --segments, --horizon, --keep-all, ...
    seed: int = 0                 # draws the dreams' starts (and any action noise)


def world_dir(out: Path) -> Path:
    return Path(out) / "world"


def imagined_dir(out: Path, name: str) -> Path:
    return Path(out) / "imagined" / name


def check_imaginations(study, path: Path) -> None:
    """Each imagination dreams with an earlier, real-data row; each imagined row names an imagination."""
    names = [m.name for m in study.methods]
    known = {im.name: im for im in study.imaginations}
    if len(known) != len(study.imaginations):
        raise ConfigError(f"{path}: imaginations: a name is given twice ({', '.join(im.name for im in study.imaginations)})")
    for im in study.imaginations:
        if im.policy not in names:
            raise ConfigError(f"{path}: imaginations ({im.name}).policy: {im.policy!r} is not a row of the study "
                              f"({', '.join(names)})")
        dreamer = study.methods[names.index(im.policy)]
        if dreamer.imagined or dreamer.trainer != "ldt" or dreamer.sizes not in ((), (study.episodes,)):
            raise ConfigError(f"{path}: imaginations ({im.name}).policy: {im.policy!r} must be a latent row "
                              f"trained on real data at the full size (its checkpoint acts in the dream)")
    for i, m in enumerate(study.methods):
        if not m.imagined:
            continue
        if m.imagined not in known:
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).imagined: {m.imagined!r} is not an imagination "
                              f"of the study ({', '.join(known) or 'none given'})")
        if not 0 < m.imagined_fraction <= 0.5:
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).imagined_fraction: {m.imagined_fraction} is not "
                              "in (0, 0.5] (at most half a batch is imagined)")
        if names.index(known[m.imagined].policy) >= i:  # chunks run in the listed order
            raise ConfigError(f"{path}: methods[{i}] ({m.name}): its dreams' row {known[m.imagined].policy!r} must "
                              "be listed before it")
        if m.trainer != "ldt" or m.relabelled or m.sizes not in ((), (study.episodes,)):
            raise ConfigError(f"{path}: methods[{i}] ({m.name}): an imagined row is an `ldt train` row at the "
                              "full size on the plain latent data")


def imagination_cells(out: Path, study, latent: Path, ready_cell) -> list:
    """The world-model cell and one `imagine/NAME` cell per imagination (none without imaginations).
    `ready_cell(method)`: the id of the cell after which that row's seed-0 `selected` checkpoint is final."""
    from ldt.benchmark.cells import Cell
    from ldt.benchmark.study import run_dir

    if not study.imaginations:
        return []
    world = world_dir(out)
    cells = [Cell(WORLD, ["train-world-model", "--dataset", str(latent), "--out", str(world), "--seed", "0",
                          "--threads", "1", *study.world_model_flags], output=world, resume_flag=True,
                  weight=float("inf"))]
    rows = {m.name: m for m in study.methods}
    for im in study.imaginations:
        dreamer = rows[im.policy]
        policy = run_dir(out, dreamer, study.episodes, 0) / "selected"
        cells.append(Cell(f"imagine/{im.name}", ["imagine", "--world-model", str(world), "--policy", str(policy),
                                                 "--out", str(imagined_dir(out, im.name)), "--seed", str(im.seed),
                                                 "--threads", "1", *im.flags],
                          deps=(WORLD, ready_cell(dreamer)), output=imagined_dir(out, im.name),
                          weight=float("inf")))
    return cells


def imagined_flags(out: Path, m) -> tuple[list[str], tuple[str, ...]]:
    """An imagined row's extra `ldt train` flags and the cell they wait for (nothing for a real-data row)."""
    if not m.imagined:
        return [], ()
    return (["--imagined", str(imagined_dir(out, m.imagined)), "--imagined-fraction", f"{m.imagined_fraction:g}"],
            (f"imagine/{m.imagined}",))


def imagination_estimates(study, costs: dict) -> dict[str, float]:
    """The world model's and the dreams' CPU-seconds from `costs` (`world_cpu_s_per_step` at the flags' --steps,
    `imagine_cpu_s_per_segment` at their --segments); 0 where the costs do not measure them."""
    if not study.imaginations:
        return {}
    steps = _flag(study.world_model_flags, "--steps", 0)
    out = {WORLD: steps * float(costs.get("world_cpu_s_per_step", 0.0))}
    for im in study.imaginations:
        out[f"imagine/{im.name}"] = _flag(im.flags, "--segments", 64) * float(costs.get("imagine_cpu_s_per_segment",
                                                                                          0.0))
    return out


def imagination_lines(out: Path, study) -> list[str]:
    """results.md's account of each imagined dataset: who dreamt, how many dreams were kept, which rows learn
    from it (an imagination not yet made: "not yet")."""
    import json

    if not study.imaginations:
        return []
    lines = ["## Imagined data", "", "| imagination | dreams of | flags | kept / tried | rows learning from it |",
             "|---|---|---|---|---|"]
    for im in study.imaginations:
        meta = imagined_dir(out, im.name) / "meta" / "ldt.json"
        rec = json.loads(meta.read_text()).get("imagined", {}) if meta.is_file() else {}
        kept = f"{rec['kept']} / {rec['tried']}" if "kept" in rec else "not yet"
        users = ", ".join(f"{m.name} ({m.imagined_fraction:g} of each batch)" for m in study.methods
                          if m.imagined == im.name)
        lines.append(f"| {im.name} | {im.policy} seed 0 | `{' '.join(im.flags)}` | {kept} | {users} |")
    return [*lines, "", f"World model: `ldt train-world-model {' '.join(study.world_model_flags)}` "
                        f"({world_dir(out) / 'README.md'}: its holdout metrics).", ""]


def _flag(flags: tuple[str, ...], name: str, default: int) -> int:
    return int(flags[flags.index(name) + 1]) if name in flags else default


__all__ = ["StudyImagination", "WORLD", "world_dir", "imagined_dir", "check_imaginations", "imagination_cells",
           "imagined_flags", "imagination_estimates", "imagination_lines"]
