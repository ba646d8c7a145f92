"""`ldt benchmark`: every offline method × training seeds on one latent dataset, evaluated alike, into results.md.

    ldt benchmark --preset cpu --out runs/bench          # data (ldt reproduce's stages) + the whole table
    ldt benchmark --preset tiny --dataset LATENT --out D # on an existing latent dataset

The work is a set of cells, each one `ldt` command run as its own process (its log in `OUT/logs/`):
`data` (`ldt reproduce --data-only`: online policies, collect, VAE, encode), `relabel` (QDT's column),
`train/METHOD/seedS`, `select/METHOD/seedS` (`ldt select-target`), `eval/METHOD/seedS`, `eval/behaviour/SPEC` and `curve/METHOD/target=R` (the DT's
achieved-vs-target return). Cells run in parallel on `--workers` cores (default: every core), longest
first, each on one torch thread; a cell is done once `OUT/cells/CELL.json` is written (after its command
exited 0), so after an interruption the same command skips finished cells and continues a half-trained
one with `--resume`. Every stage is seeded and bounded by steps, so the same command gives the same table.

Protocol (issue 10): every offline method is trained with `--seeds` training seeds on the same data and
the same sample budget (`epochs` passes over the dataset's frames: steps = epochs × frames / batch), and
the LAST checkpoint of each run is evaluated (no checkpoint or target is picked on test episodes; a DT
that picks its target return does so on validation seeds, `ldt select-target`). Every row, the
behaviour policies included, is evaluated on the same test seeds (`ldt eval --seed TEST_SEED`), which are
checked disjoint from the data's seeds and from the validation seeds before anything runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from ldt.argtypes import positive_float, positive_int
from ldt.benchmark_cells import Cell, Ledger, _slug, execute  # noqa: F401  (the cells run on datatrove)
from ldt.benchmark_cells import add_arguments as add_engine_arguments
from ldt.benchmark_cells import check_failed, engine_options
from ldt.benchmark_study import STUDIES, run_study
from ldt.errors import DataError, UsageError
from ldt.runs import atomic_write_text

TEST_SEED = 777_000_001   # = ldt.reproduce.EVAL_SEED: the test seeds of every table ldt writes
MARKER_KIND = "benchmark"


@dataclass(frozen=True)
class Method:
    """One row: `ldt train MODEL FLAGS` (or a behaviour policy's row, added from the data)."""

    name: str
    model: str
    flags: tuple[str, ...] = ()
    batch_size: int = 64
    dataset: str = "latent"      # "latent", or "relabelled" (the QDT column's derivative dataset)
    curve: bool = False          # evaluate seed 0 at several target returns (return-conditioned models)
    select: bool = False         # choose the target return on validation seeds after training (`--select-target`)
    weight: float = 1.0          # relative cost per step, only to start long cells first
    trainer: str = "ldt"         # "ldt" (`ldt train MODEL` on the latent data) or "lerobot" (`ldt train-lerobot
                                 # MODEL`: lerobot-train on the raw frames + observation.state, `lerobot:` eval)


DT_FAMILY = dict(batch_size=64)
Q_FAMILY = dict(batch_size=256)
QDT_COLUMN = "return_to_go_qdt"

METHODS: dict[str, Method] = {m.name: m for m in [
    Method("dt", "dt", curve=True, select=True, weight=1.0, **DT_FAMILY),
    Method("dt-qdt", "dt", ("--rtg-column", QDT_COLUMN), dataset="relabelled", curve=True, select=True, weight=1.0,
           **DT_FAMILY),
    Method("reinformer", "reinformer", weight=1.1, **DT_FAMILY),
    Method("bc", "bc", weight=0.7, **DT_FAMILY),
    Method("bc-10%", "bc", ("--top-percent", "10"), weight=0.7, **DT_FAMILY),
    Method("bc-mlp", "bc-mlp", weight=0.05, **DT_FAMILY),
    Method("d3rlpy-dt", "d3rlpy-dt", weight=1.3, **DT_FAMILY),
    Method("iql", "iql", weight=0.6, **Q_FAMILY),
    Method("cql", "cql", weight=2.5, **Q_FAMILY),
    Method("td3bc", "td3bc", weight=0.5, **Q_FAMILY),
    # LeRobot's ACT on the pixels the latent methods never see (ldt.train_lerobot's sizes): ~9 CPU s per batch-64
    # step on one thread (ResNet-18 on 96x96 frames + video decoding) against ~0.33 s for the DT, so ~28x; at the
    # cpu preset's budget a seed is ~5 CPU hours. Not in the presets' default rows: `--methods act` adds it
    Method("act", "act", batch_size=64, trainer="lerobot", weight=28.0),
]}
LDT_METHODS = [m for m in METHODS if METHODS[m].trainer == "ldt"]


@dataclass
class BenchPreset:
    data_preset: str                       # the `ldt reproduce` preset whose stages make the data
    seeds: int = 3
    epochs: float = 3.0                    # passes over the dataset's frames, every method alike
    train_preset: str = "cpu"              # `ldt train --preset`
    methods: list[str] = field(default_factory=lambda: list(LDT_METHODS))
    eval_episodes: int = 20
    eval_max_steps: int | None = None
    curve_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25)  # of the best return in the data
    curve_episodes: int = 10
    relabel_flags: tuple[str, ...] = ()
    # `--select-target` candidates, as fractions of the best return in the data, and episodes per candidate
    select_fractions: tuple[float, ...] = (0.8, 1.0, 1.2, 1.4)
    val_episodes: int = 5
    val_max_steps: int | None = None


CPU_METHODS = [m for m in LDT_METHODS if m != "d3rlpy-dt"]
PRESETS: dict[str, BenchPreset] = {
    "tiny": BenchPreset(data_preset="tiny", seeds=2, epochs=0.5, train_preset="tiny", eval_episodes=2,
                        eval_max_steps=40, curve_fractions=(0.5, 1.0), curve_episodes=1,
                        relabel_flags=("--value-steps", "20"), select_fractions=(0.5, 1.0), val_episodes=1,
                        val_max_steps=40),
    # sized for <= 3 h wall on 2 cores (estimate from measured per-step costs: ldt.benchmark's README
    # section); d3rlpy's DT (1.24x ldt's DT per step) is left out of the default rows to fit, `--methods` adds it
    "cpu": BenchPreset(data_preset="cpu", seeds=3, epochs=2.0, methods=CPU_METHODS),
    "cpu-best": BenchPreset(data_preset="cpu-best", seeds=3, epochs=2.0, methods=CPU_METHODS),
}


# ---- planning ------------------------------------------------------------------------------------
def _dataset_facts(latent: Path) -> dict:
    """Frames, seeds, the best return and the behaviour policy specs of a latent dataset."""
    import numpy as np

    from ldt.contracts import read_columns, read_ldt_meta

    cols = read_columns(latent, ["seed", "return_to_go", "frame_index"])
    starts = cols["frame_index"] == 0
    meta = read_ldt_meta(latent)
    specs = [p["spec"] for p in meta.get("policies", [])]
    return {"frames": int(len(cols["seed"])), "seeds": sorted({int(s) for s in np.unique(cols["seed"])}),
            "best_return": float(cols["return_to_go"][starts].max()), "behaviour": list(dict.fromkeys(specs))}


def check_test_seeds(test: list[int], data_seeds: list[int], val: list[int]) -> None:
    for what, other in (("the dataset's episodes", data_seeds), ("the validation seeds", val)):
        overlap = sorted(set(test) & set(other))
        if overlap:
            raise UsageError(f"{len(overlap)} test seed(s) are also {what} (e.g. {overlap[:3]}); "
                             "choose another --test-seed")


def method_steps(method: Method, preset: BenchPreset, frames: int) -> int:
    """The same sample budget for every method: `epochs` passes over the frames at the method's batch size."""
    return max(1, math.ceil(preset.epochs * frames / method.batch_size))


def plan(out: Path, preset: BenchPreset, methods: list[Method], facts: dict, latent: Path,
         test_seed: int, val_renderer: str = "exact") -> list[Cell]:
    """Every cell of the table. `val_renderer` draws the target search's validation episodes (select-target);
    test episodes are always the exact renderer's (pixel-identical to CarRacing-v3)."""
    eval_common = ["--episodes", str(preset.eval_episodes), "--seed", str(test_seed), "--workers", "1", "--force"]
    if preset.eval_max_steps:
        eval_common += ["--max-steps", str(preset.eval_max_steps)]
    cells: list[Cell] = []
    for spec in facts["behaviour"]:
        cells.append(Cell(f"eval/behaviour/{spec}", ["eval", "--policy", spec, *eval_common,
                                                     "--out", str(out / "eval" / "behaviour" / f"{_slug(spec)}.json")],
                          weight=0.2))
    relabelled = out / "latent_qdt"
    if any(m.dataset == "relabelled" for m in methods):
        cells.append(Cell("relabel", ["relabel", "--dataset", str(latent), "--out", str(relabelled),
                                      "--column", QDT_COLUMN, "--seed", "0", *preset.relabel_flags],
                          output=relabelled, weight=float("inf")))  # first: three training runs wait on it
    for m in methods:
        data = relabelled if m.dataset == "relabelled" else latent
        steps = method_steps(m, preset, facts["frames"])
        for s in range(preset.seeds):
            ckpt = out / "runs" / m.name / f"seed{s}"
            verb, data = ("train-lerobot", Path(facts["raw"])) if m.trainer == "lerobot" else ("train", data)
            train = Cell(f"train/{m.name}/seed{s}",
                         [verb, m.model, "--dataset", str(data), "--out", str(ckpt), "--preset",
                          _lerobot_preset(preset) if m.trainer == "lerobot" else preset.train_preset,
                          "--steps", str(steps), "--batch-size", str(m.batch_size), "--seed", str(s),
                          "--threads", "1", *m.flags],
                         deps=("relabel",) if m.dataset == "relabelled" else (), output=ckpt, resume_flag=True,
                         weight=m.weight * steps * m.batch_size)
            cells.append(train)
            ready = train.id
            if m.select:
                # the finished checkpoint's target chosen on validation seeds (disjoint from the test seeds:
                # checked in `run`); config.json records both, `ldt eval` then uses it
                targets = ",".join(f"{round(f * facts['best_return'], 1):g}" for f in preset.select_fractions)
                argv = ["select-target", "--policy", str(ckpt), "--candidates", targets,
                        "--episodes", str(preset.val_episodes)]
                if preset.val_max_steps:
                    argv += ["--max-steps", str(preset.val_max_steps)]
                if val_renderer != "exact":
                    argv += ["--renderer", val_renderer]
                cells.append(Cell(f"select/{m.name}/seed{s}", argv, deps=(train.id,),
                                  weight=0.2 * len(preset.select_fractions)))
                ready = f"select/{m.name}/seed{s}"
            cells.append(Cell(f"eval/{m.name}/seed{s}",
                              ["eval", "--policy", f"lerobot:{ckpt}" if m.trainer == "lerobot" else str(ckpt),
                               *eval_common,
                               "--out", str(out / "eval" / m.name / f"seed{s}.json")], deps=(ready,), weight=0.3))
        if m.curve:
            for frac in preset.curve_fractions:
                target = round(frac * facts["best_return"], 1)
                argv = ["eval", "--policy", str(out / "runs" / m.name / "seed0"), "--target-return", str(target),
                        "--episodes", str(preset.curve_episodes), "--seed", str(test_seed), "--workers", "1",
                        "--force", "--out", str(out / "curve" / m.name / f"target{target:g}.json")]
                if preset.eval_max_steps:
                    argv += ["--max-steps", str(preset.eval_max_steps)]
                cells.append(Cell(f"curve/{m.name}/target={target:g}", argv, deps=(f"train/{m.name}/seed0",),
                                  weight=0.1))
    return cells


def _lerobot_preset(preset: BenchPreset) -> str:
    """ldt.train_lerobot's size for this benchmark preset (tiny or cpu)."""
    return "tiny" if preset.train_preset == "tiny" else "cpu"


def raw_source(latent: Path) -> Path:
    """The raw dataset a latent one was encoded from (its meta/ldt.json `source`): LeRobot's rows train on it."""
    from ldt.contracts import read_ldt_meta
    from ldt.hub import resolve_dataset

    src = read_ldt_meta(latent).get("source") or {}
    if not src.get("repo_id"):
        raise DataError(f"{latent}: meta/ldt.json names no source dataset; LeRobot rows need the raw frames")
    rev = src.get("revision")
    return Path(resolve_dataset(src["repo_id"] if not rev or Path(src["repo_id"]).is_dir()
                                else f"{src['repo_id']}@{rev}").root)


# ---- the command -----------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=[*PRESETS, *STUDIES], default="tiny",
                        help="a table (tiny, cpu, cpu-best) or the paper-scale study (paper-data: ldt.benchmark_study)")
    parser.add_argument("--estimate", action="store_true",
                        help="paper-data: print the study's CPU-hours from measured costs (--costs) and stop")
    parser.add_argument("--costs", type=Path, default=Path("docs/results/paper_data/costs.json"),
                        help="per-update and per-env-step CPU costs (scripts/study_costs.py) for --estimate")
    parser.add_argument("--out", type=Path, required=True, help="folder for the data, every run and results.md")
    parser.add_argument("--dataset", type=Path, default=None, metavar="LATENT_DIR",
                        help="use this latent dataset instead of making the preset's data (no `data` cell)")
    parser.add_argument("--methods", default=None, metavar="M1,M2,...",
                        help=f"rows to run (default: the preset's): {', '.join(METHODS).replace('%', '%%')}")
    parser.add_argument("--seeds", type=positive_int, default=None, help="training seeds per method (default 3)")
    parser.add_argument("--epochs", type=positive_float, default=None,
                        help="passes over the data's frames for every method (the preset's sample budget)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="cells in parallel (default: every core, os.cpu_count())")
    parser.add_argument("--test-seed", type=positive_int, default=TEST_SEED, help="draws the test seeds")
    parser.add_argument("--validation-renderer", choices=["exact", "fast"], default="exact",
                        help="draws the validation episodes of the DT's target search (fast: ~2x cheaper episodes, "
                             "other pixels; see the README's Renderers); test episodes always use exact")
    add_engine_arguments(parser)  # --executor local|ray|slurm: the cells as datatrove tasks (ldt.benchmark_cells)


def _settings(args, preset: BenchPreset, names: list[str]) -> dict:
    """What a resume must repeat: benchmark.json keeps it, and another command on the same --out is refused."""
    settings = {"preset": args.preset, "methods": names, "seeds": preset.seeds, "epochs": preset.epochs,
                "test_seed": args.test_seed,
                "dataset": str(args.dataset.resolve()) if args.dataset else None}
    if args.validation_renderer != "exact":  # (absent when exact: benchmarks started before the flag resume)
        settings["validation_renderer"] = args.validation_renderer
    return settings


def run(args) -> int:
    from dataclasses import replace

    from ldt.collect import draw_seeds
    from ldt.runs import claim

    if args.preset in STUDIES:  # the paper-scale study: its own plan, chunks and report (ldt.benchmark_study)
        return run_study(args)

    preset = replace(PRESETS[args.preset], seeds=args.seeds or PRESETS[args.preset].seeds,
                     epochs=args.epochs or PRESETS[args.preset].epochs)
    names = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else list(preset.methods)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise UsageError(f"--methods: unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    methods = [METHODS[m] for m in names]
    engine = engine_options(args, args.workers or os.cpu_count() or 1)  # --workers: cells at once
    out = args.out.resolve()
    claim(out, MARKER_KIND, resume=(out / "benchmark.json").is_file(),
          resumable=lambda d: (d / "benchmark.json").is_file())
    state_path = out / "benchmark.json"
    settings = _settings(args, preset, names)
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"settings": settings, "wall_s": 0.0}
    if state["settings"] != settings:
        raise UsageError(f"{out} holds a benchmark with other settings ({state['settings']}); "
                         "use the same command to resume it, or another --out")
    atomic_write_text(state_path, json.dumps(state, indent=2) + "\n")
    ledger = Ledger(out)
    t0 = time.perf_counter()
    before = float(state["wall_s"])

    def save_wall() -> None:
        state["wall_s"] = before + time.perf_counter() - t0
        atomic_write_text(state_path, json.dumps(state, indent=2) + "\n")

    if args.dataset is None:
        data = Cell("data", ["reproduce", "--preset", preset.data_preset, "--out", str(out / "data"), "--data-only",
                             "--workers", str(engine.workers), "--threads", "1"])
        if (failed := execute([data], out, ledger, replace(engine, workers=1), save_wall)) is None:
            return 0  # submitted to Slurm: the same command, rerun once it is done, plans the table
        check_failed(out, failed)  # one line: the data cell failed, and its log
        latent = out / "data" / "latent"
    else:
        latent = args.dataset.resolve()
    facts = {**_dataset_facts(latent), "latent": str(latent)}
    if any(m.trainer == "lerobot" for m in methods):
        facts["raw"] = str(raw_source(latent))
    from ldt.select_target import DEFAULT_VAL_SEED

    test = draw_seeds(args.test_seed, max(preset.eval_episodes, preset.curve_episodes))
    check_test_seeds(test, facts["seeds"], draw_seeds(DEFAULT_VAL_SEED, max(50, preset.val_episodes)))
    cells = plan(out, preset, methods, facts, latent, args.test_seed, val_renderer=args.validation_renderer)
    if (failed := execute(cells, out, ledger, engine, save_wall)) is None:
        return 0  # submitted to Slurm: the same command, rerun once the cells are done, writes the table
    save_wall()
    from ldt.benchmark_report import write_results

    write_results(out, preset, methods, facts, ledger, wall_s=state["wall_s"], session_s=time.perf_counter() - t0)
    print(f"[benchmark] wall time {(time.perf_counter() - t0) / 60:.1f} min this run, "
          f"{state['wall_s'] / 60:.1f} min in all runs of {out}; results: {out / 'results.md'}")
    check_failed(out, failed)  # one line: the failed cell(s), their logs, the cells that waited on them
    return 0


__all__ = ["METHODS", "PRESETS", "Method", "BenchPreset", "Cell", "plan", "execute", "method_steps", "run",
           "add_arguments", "check_test_seeds", "TEST_SEED"]
