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
    # one imagined dataset per training seed: seed s of a row learns from the dreams of the dreaming row's seed s
    # (at --seed seed + s), so each training seed replicates the whole chain but the world model
    per_seed: bool = False


def world_dir(out: Path) -> Path:
    return Path(out) / "world"


def imagined_dir(out: Path, name: str, seed: int | None = None) -> Path:
    """OUT/imagined/NAME, or OUT/imagined/NAME/seedS for a `per_seed` imagination's seed S."""
    return Path(out) / "imagined" / name / ("" if seed is None else f"seed{seed}")


def dream_cell(name: str, seed: int | None = None) -> str:
    return f"imagine/{name}" + ("" if seed is None else f"/seed{seed}")


def dream_seeds(study, im: StudyImagination) -> list[int | None]:
    """The seeds an imagination dreams for: [None] (one dataset), or every training seed of the rows using it."""
    if not im.per_seed:
        return [None]
    return list(range(max([m.seeds for m in study.methods if m.imagined == im.name], default=0)))


def check_imaginations(study, path: Path) -> None:
    """Each imagination dreams with an earlier, real-data row; each imagined row names an imagination."""
    from ldt.models.registry import model_trainer

    names = [m.name for m in study.methods]
    known = {im.name: im for im in study.imaginations}
    if len(known) != len(study.imaginations):
        raise ConfigError(f"{path}: imaginations: a name is given twice ({', '.join(im.name for im in study.imaginations)})")
    for j, im in enumerate(study.imaginations):
        where = f"{path}: imaginations[{j}] ({im.name})"
        if not im.name or im.name != im.name.strip() or any(c in im.name for c in "/\\") or im.name in (".", ".."):
            raise ConfigError(f"{where}.name: {im.name!r} names a folder (OUT/imagined/NAME): no '/', not empty")
        if im.policy not in names:
            raise ConfigError(f"{where}.policy: {im.policy!r} is not a row of the study ({', '.join(names)})")
        dreamer = study.methods[names.index(im.policy)]
        if dreamer.imagined or dreamer.trainer != "ldt" or dreamer.sizes not in ((), (study.episodes,)):
            raise ConfigError(f"{where}.policy: {im.policy!r} must be a latent row trained on real data at the full "
                              "size (its checkpoint acts in the dream)")
        users = [m for m in study.methods if m.imagined == im.name]
        if dreamer.side and not all(m.side for m in users):  # the side questions' chunks run last
            raise ConfigError(f"{where}.policy: {im.policy!r} is a side question; a table row cannot wait for it")
    for i, m in enumerate(study.methods):
        if not m.imagined:
            continue
        if m.imagined not in known:
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).imagined: {m.imagined!r} is not an imagination "
                              f"of the study ({', '.join(known) or 'none given'})")
        if not 0 < m.imagined_fraction <= 0.5:
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).imagined_fraction: {m.imagined_fraction} is not "
                              "in (0, 0.5] (at most half a batch is imagined)")
        dreamer = study.methods[names.index(known[m.imagined].policy)]
        if known[m.imagined].per_seed and m.seeds > dreamer.seeds:
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).seeds: {m.seeds}, but its per-seed dreams come from "
                              f"{dreamer.name}'s {dreamer.seeds} training seeds")
        if names.index(known[m.imagined].policy) >= i:  # chunks run in the listed order
            raise ConfigError(f"{path}: methods[{i}] ({m.name}): its dreams' row {known[m.imagined].policy!r} must "
                              "be listed before it")
        if m.trainer != "ldt" or m.relabelled or m.sizes not in ((), (study.episodes,)):
            raise ConfigError(f"{path}: methods[{i}] ({m.name}): an imagined row is an `ldt train` row at the "
                              "full size on the plain latent data")
        if model_trainer(m.model) is not None:  # (as `ldt train --imagined` refuses it, but before any cell runs)
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).model: {m.model} trains with its own sampler; "
                              "dt, bc and reinformer learn from imagined data")
        # (an imagined mopo row is refused by the line above: mopo dreams its own transitions)
    for i, m in enumerate(study.methods):
        if m.model == "mopo" and (m.trainer != "ldt" or m.relabelled or m.sizes not in ((), (study.episodes,))):
            raise ConfigError(f"{path}: methods[{i}] ({m.name}): a mopo row learns in the study's world model, "
                              "trained on the full latent data: it runs at the full size on the plain latent data")
    _check_used(study, path)


def uses_world(study) -> bool:
    """Whether the study trains a world model: for its imaginations' dreams, or for its mopo rows to learn in."""
    return bool(study.imaginations) or any(m.model == "mopo" for m in study.methods)


def _check_used(study, path: Path) -> None:
    for j, im in enumerate(study.imaginations):
        if not any(m.imagined == im.name for m in study.methods):  # its dreams would be planned, and never run
            raise ConfigError(f"{path}: imaginations[{j}] ({im.name}): no row learns from it (a row's "
                              f"`imagined = {im.name!r}`)")


def imagination_cells(out: Path, study, latent: Path, chosen) -> list:
    """The world-model cell and one `imagine/NAME` cell per imagination, or `imagine/NAME/seedS` per seed (none
    without imaginations). `chosen(method, seed)`: that row's chosen checkpoint (RUN/selected) and the id of the
    cell after which it is final."""
    from ldt.benchmark.cells import Cell

    if not uses_world(study):
        return []
    world = world_dir(out)
    cells = [Cell(WORLD, ["train-world-model", "--dataset", str(latent), "--out", str(world), "--seed", "0",
                          "--threads", "1", *study.world_model_flags], output=world, resume_flag=True,
                  weight=float("inf"))]
    rows = {m.name: m for m in study.methods}
    for im in study.imaginations:
        dreamer = rows[im.policy]
        for seed in dream_seeds(study, im):
            policy, ready = chosen(dreamer, seed or 0)
            dest = imagined_dir(out, im.name, seed)
            cells.append(Cell(dream_cell(im.name, seed), ["imagine", "--world-model", str(world), "--policy",
                                                          str(policy), "--out", str(dest), "--seed",
                                                          str(im.seed + (seed or 0)), "--threads", "1", *im.flags],
                              deps=(WORLD, ready), output=dest, weight=float("inf")))
    return cells


def imagined_flags(out: Path, study, m, seed: int) -> tuple[list[str], tuple[str, ...]]:
    """Training seed `seed` of row `m`: its extra `ldt train` flags and the cell they wait for (nothing for a
    real-data row)."""
    if m.model == "mopo":  # it dreams its own rollouts in the study's world model while it trains
        return ["--world-model", str(world_dir(out))], (WORLD,)
    if not m.imagined:
        return [], ()
    im = next(im for im in study.imaginations if im.name == m.imagined)
    which = seed if im.per_seed else None
    return (["--imagined", str(imagined_dir(out, im.name, which)), "--imagined-fraction",
             f"{m.imagined_fraction:g}"], (dream_cell(im.name, which),))


def needed(cells: list, ledger) -> list:
    """The cells without the world model and dreams that no unfinished cell still needs: a study restored on the
    next machine (scripts/study_state.py: results only) does not retrain its world model or dream again for rows
    that are finished."""
    todo = {c.id for c in cells if not ledger.done(c.id)}
    prereq = {c.id for c in cells if c.id == WORLD or c.id.startswith("imagine/")}
    drop = set()
    for cid in sorted(prereq, key=lambda c: c == WORLD):  # the dreams first: the world model serves only them
        users = [c.id for c in cells if cid in c.deps and c.id not in drop]
        if cid in todo and not any(u in todo for u in users):
            drop.add(cid)
    return [c for c in cells if c.id not in drop]


def check_same_world(out: Path) -> None:
    """OUT/world_hash.json pins the world model every dream of the study came from; one retrained for the rows
    still to finish (after a restore) must be the same, else the rows would compare dreams of two models."""
    import json

    from ldt.core.errors import UsageError
    from ldt.data.contracts import folder_hash

    model = world_dir(out) / "model.safetensors"
    if not model.is_file():
        return
    path, current = Path(out) / "world_hash.json", folder_hash(world_dir(out), patterns=("model.safetensors",))
    if not path.is_file():
        path.write_text(json.dumps({"model": current}, indent=2) + "\n")
        return
    pinned = json.loads(path.read_text())["model"]
    if pinned != current:
        raise UsageError(f"{world_dir(out)}: this world model ({current[:12]}…) differs from the one the study's "
                         f"dreams came from ({pinned[:12]}…; another CPU kind rounds its training differently); "
                         "finish the study on a CPU like the first")


def imagination_estimates(study, costs: dict) -> dict[str, float]:
    """The world model's and the dreams' CPU-seconds from `costs` (`world_cpu_s_per_step` at the flags' --steps,
    `imagine_cpu_s_per_segment`, or `imagine_keep_all_cpu_s_per_segment` for --keep-all, at their --segments); 0
    where the costs do not measure them."""
    if not uses_world(study):
        return {}
    from ldt.models.world.configuration_world import PRESETS  # no --steps: the --preset's (cpu unless given)

    preset = _flag(study.world_model_flags, "--preset", "cpu")
    steps = int(_flag(study.world_model_flags, "--steps", PRESETS.get(preset, {}).get("steps", 0)))
    out = {WORLD: steps * float(costs.get("world_cpu_s_per_step", 0.0))}
    for im in study.imaginations:
        # every dream kept writes ~3x the frames (pilot 2: 0.86 vs 0.27 CPU-s a segment)
        key = "imagine_keep_all_cpu_s_per_segment" if "--keep-all" in im.flags else "imagine_cpu_s_per_segment"
        per_segment = float(costs.get(key, costs.get("imagine_cpu_s_per_segment", 0.0)))
        for seed in dream_seeds(study, im):
            out[dream_cell(im.name, seed)] = int(_flag(im.flags, "--segments", 64)) * per_segment
    return out


def imagination_lines(out: Path, study) -> list[str]:
    """results.md's account of each imagined dataset: who dreamt, how many dreams were kept, which rows learn
    from it (an imagination not yet made: "not yet")."""
    import json

    if not uses_world(study):
        return []
    mopo = [m.name for m in study.methods if m.model == "mopo"]
    learners = f"; {', '.join(mopo)} learn in its dream (mopo)" if mopo else ""
    world_line = [f"World model: `ldt train-world-model {' '.join(study.world_model_flags)}` "
                  f"(OUT/world/README.md: its holdout metrics){learners}.", ""]
    if not study.imaginations:
        return world_line
    lines = ["## Imagined data", "", "| imagination | dreams of | flags | kept / tried | rows learning from it |",
             "|---|---|---|---|---|"]
    for im in study.imaginations:
        seeds = dream_seeds(study, im)
        metas = [imagined_dir(out, im.name, s) / "meta" / "ldt.json" for s in seeds]
        recs = [json.loads(p.read_text()).get("imagined", {}) for p in metas if p.is_file()]
        kept = (f"{sum(r['kept'] for r in recs)} / {sum(r['tried'] for r in recs)}"
                + (f" ({len(recs)} of {len(seeds)} seeds)" if im.per_seed else "") if recs else "not yet")
        users = ", ".join(f"{m.name} ({m.imagined_fraction:g} of each batch)" for m in study.methods
                          if m.imagined == im.name)
        who = f"{im.policy} seed {'s (each seed its own)' if im.per_seed else 0}"
        lines.append(f"| {im.name} | {who} | `{' '.join(im.flags)}` | {kept} | {users} |")
    return [*lines, "", *world_line]


def _flag(flags: tuple[str, ...], name: str, default):
    """The value after `name` in a command's flags, or `default`."""
    return flags[flags.index(name) + 1] if name in flags else default


__all__ = ["StudyImagination", "WORLD", "uses_world", "needed", "check_same_world", "world_dir", "imagined_dir", "dream_cell",
           "dream_seeds", "check_imaginations", "imagination_cells", "imagined_flags", "imagination_estimates",
           "imagination_lines"]
