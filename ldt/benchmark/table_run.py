"""Runs a table preset (`ldt benchmark --preset tiny|cpu|cpu-best`): the data cell unless `--dataset` is given,
then every method x training seed as cells on the engine (ldt.benchmark.cells), then results.md.

Protocol (issue 10): every offline method is trained with `--seeds` training seeds on the same data and the same
sample budget (`epochs` passes over the dataset's frames: steps = epochs x frames / batch), and the LAST checkpoint
of each run is evaluated (no checkpoint or target is picked on test episodes; a DT that picks its target return does
so on validation seeds, `ldt select-target`). Every row, the behaviour policies included, is evaluated on the same
test seeds, checked disjoint from the data's seeds and from the validation seeds before anything runs.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from ldt.benchmark.cells import Cell, Ledger, check_failed, engine_options, execute
from ldt.benchmark.data import check_test_seeds, raw_source, study_data
from ldt.benchmark.data import dataset_facts as _dataset_facts
from ldt.benchmark.plan import plan
from ldt.benchmark.presets import METHODS, PRESETS, BenchPreset
from ldt.benchmark.state import open_benchmark
from ldt.core.errors import UsageError


def _settings(args, preset: BenchPreset, names: list[str], data: str | None) -> dict:
    """What a resume must repeat: benchmark.json keeps it, and another command on the same --out is refused."""
    settings = {"preset": args.preset, "methods": names, "seeds": preset.seeds, "epochs": preset.epochs,
                "test_seed": args.test_seed,
                "dataset": data}
    if args.validation_renderer != "exact":  # (absent when exact: benchmarks started before the flag resume)
        settings["validation_renderer"] = args.validation_renderer
    return settings


def run_table(args) -> int:
    """`ldt benchmark --preset TABLE`: the data, the cells, results.md (a study goes to run_study first)."""
    from dataclasses import replace

    from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds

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


__all__ = ["run_table"]
