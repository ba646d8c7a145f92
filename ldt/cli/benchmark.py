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
import os
import time
from pathlib import Path

from ldt.core.argtypes import positive_float, positive_int
from ldt.benchmark.data import raw_source
from ldt.benchmark.cells import Cell, Ledger, cell_slug, execute  # noqa: F401  (the cells run on datatrove)
from ldt.benchmark.cells import add_arguments as add_engine_arguments
from ldt.benchmark.cells import check_failed, engine_options
from ldt.benchmark.data import check_test_seeds, study_data
from ldt.benchmark.data import dataset_facts as _dataset_facts
from ldt.benchmark.presets import (CPU_METHODS, DT_FAMILY, LDT_METHODS, METHODS, PRESETS, Q_FAMILY,  # noqa: F401
                                   QDT_COLUMN, BenchPreset, Method, method_steps)
from ldt.benchmark.state import MARKER_KIND, open_benchmark  # noqa: F401
from ldt.benchmark.study_run import run_study
from ldt.core.errors import UsageError
from ldt.benchmark.plan import TEST_SEED, plan


# ---- the command -----------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="tiny", metavar="TABLE|FILE.toml|STUDY",
                        help="a table (tiny, cpu, cpu-best), a study's preset file (experiments/*/preset.toml), or, "
                             "in a source checkout, a study's name (paper-data, paper-history; experiments/README.md)")
    parser.add_argument("--estimate", action="store_true",
                        help="a study: print its CPU-hours from measured costs (--costs) and stop")
    parser.add_argument("--costs", type=Path, default=Path("docs/results/paper_data/costs.json"),
                        help="per-update and per-env-step CPU costs (scripts/study_costs.py) for --estimate")
    parser.add_argument("--out", type=Path, required=True, help="folder for the data, every run and results.md")
    parser.add_argument("--dataset", "--data", dest="dataset", default=None, metavar="LATENT_DIR|ID[@REV]",
                        help="run on this latent dataset, a folder or a Hub id (as `ldt push --with-inputs` left it), "
                             "instead of making the preset's data (no `data` cell)")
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
    add_engine_arguments(parser)  # --executor local|ray|slurm: the cells as datatrove tasks (ldt.benchmark.cells)


def _settings(args, preset: BenchPreset, names: list[str], data: str | None) -> dict:
    """What a resume must repeat: benchmark.json keeps it, and another command on the same --out is refused."""
    settings = {"preset": args.preset, "methods": names, "seeds": preset.seeds, "epochs": preset.epochs,
                "test_seed": args.test_seed,
                "dataset": data}
    if args.validation_renderer != "exact":  # (absent when exact: benchmarks started before the flag resume)
        settings["validation_renderer"] = args.validation_renderer
    return settings


def run(args) -> int:
    from dataclasses import replace

    from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds

    if args.preset not in PRESETS:  # a study (a file or its name): its own plan, chunks and report
        return run_study(args)
    if args.estimate:  # it must never run cells: the library presets have no cost model to estimate from
        raise UsageError(f"--estimate: only a study has a CPU estimate (a preset file, e.g. "
                         f"experiments/paper_data/preset.toml); --preset {args.preset} runs without one")

    preset = replace(PRESETS[args.preset], seeds=args.seeds or PRESETS[args.preset].seeds,
                     epochs=args.epochs or PRESETS[args.preset].epochs)
    names = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else list(preset.methods)
    unknown = [m for m in names if m not in METHODS]
    if unknown:
        raise UsageError(f"--methods: unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    methods = [METHODS[m] for m in names]
    engine = engine_options(args, args.workers or os.cpu_count() or 1)  # --workers: cells at once
    out = args.out.resolve()
    latent, pinned = study_data(args.dataset) if args.dataset else (None, None)
    save_wall = open_benchmark(out, _settings(args, preset, names, pinned))
    ledger, t0 = Ledger(out), time.perf_counter()

    if args.dataset is None:
        data = Cell("data", ["reproduce", "--preset", preset.data_preset, "--out", str(out / "data"), "--data-only",
                             "--workers", str(engine.workers), "--threads", "1"])
        if (failed := execute([data], out, ledger, replace(engine, workers=1), save_wall)) is None:
            return 0  # submitted to Slurm: the same command, rerun once it is done, plans the table
        check_failed(out, failed)  # one line: the data cell failed, and its log
        latent = out / "data" / "latent"
    facts = {**_dataset_facts(latent), "latent": str(latent)}
    if any(m.trainer == "lerobot" for m in methods):
        facts["raw"] = str(raw_source(latent))
    test = draw_seeds(args.test_seed, max(preset.eval_episodes, preset.curve_episodes))
    check_test_seeds(test, facts["seeds"], draw_seeds(DEFAULT_VAL_SEED, max(50, preset.val_episodes)))
    cells = plan(out, preset, methods, facts, Path(pinned) if pinned else latent, args.test_seed,
                 val_renderer=args.validation_renderer)  # from an id: the cells train from the id at its commit
    if (failed := execute(cells, out, ledger, engine, save_wall)) is None:
        return 0  # submitted to Slurm: the same command, rerun once the cells are done, writes the table
    wall = save_wall()
    from ldt.benchmark.report import write_results

    write_results(out, preset, methods, facts, ledger, wall_s=wall, session_s=time.perf_counter() - t0)
    print(f"[benchmark] wall time {(time.perf_counter() - t0) / 60:.1f} min this run, "
          f"{wall / 60:.1f} min in all runs of {out}; results: {out / 'results.md'}")
    check_failed(out, failed)  # one line: the failed cell(s), their logs, the cells that waited on them
    return 0


