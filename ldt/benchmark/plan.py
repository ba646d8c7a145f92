"""The benchmark's plan: every cell (data, train, select, eval) of a preset x methods x training seeds."""

from __future__ import annotations

from pathlib import Path

from ldt.benchmark.cells import Cell, Ledger, cell_slug, execute  # noqa: F401  (the cells run on datatrove)
from ldt.benchmark.presets import (CPU_METHODS, DT_FAMILY, LDT_METHODS, METHODS, PRESETS, Q_FAMILY,  # noqa: F401
                                   QDT_COLUMN, BenchPreset, Method, method_steps)
from ldt.benchmark.state import MARKER_KIND, open_benchmark  # noqa: F401


TEST_SEED = 777_000_001   # = ldt.cli.reproduce.EVAL_SEED: the test seeds of every table ldt writes


# ---- planning ------------------------------------------------------------------------------------
def plan(out: Path, preset: BenchPreset, methods: list[Method], facts: dict, latent: Path,
         test_seed: int, val_renderer: str = "exact") -> list[Cell]:
    """Every cell of the table. `val_renderer` draws the target search's validation episodes (select-target);
    test episodes are always the exact renderer's (pixel-identical to CarRacing-v3)."""
    eval_common = ["--episodes", str(preset.eval_episodes), "--seed", str(test_seed), "--workers", "1", "--force"]
    if preset.eval_max_steps:
        eval_common += ["--max-steps", str(preset.eval_max_steps)]
    cells: list[Cell] = []
    for spec in facts["behaviour"]:
        result = out / "eval" / "behaviour" / f"{cell_slug(spec)}.json"
        cells.append(Cell(f"eval/behaviour/{spec}", ["eval", "--policy", spec, *eval_common, "--out", str(result)],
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
    """ldt.cli.train_lerobot's size for this benchmark preset (tiny or cpu)."""
    return "tiny" if preset.train_preset == "tiny" else "cpu"


