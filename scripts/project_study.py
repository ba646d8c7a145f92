"""Projects the wall time of the paper-scale study on 1, 8 and 64 nodes from measured per-cell seconds (docs/engine.md).

    .venv/bin/python scripts/project_study.py [--bench runs/bench-engine/bench_engine.json]

Cost model: the study (`ldt benchmark --preset experiments/paper_data/preset.toml`: its cells and their estimated CPU-seconds from
ldt.benchmark.study.cell_estimates, the data stage as measured, docs/results/paper_data/costs.json) is stages
run in order (PPO -> collect -> train-vae -> encode -> train -> select -> eval); within
a stage every cell (or shard) is independent. A node runs `slots` cells at once (2: this 2-core machine, one
torch thread per cell, as `ldt benchmark` runs them). A stage then takes max(its longest cell, its total
cell-seconds / (nodes x slots)) plus one engine overhead per wave of tasks; the study is the sum of its stages.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COSTS = REPO / "docs" / "results" / "paper_data" / "costs.json"
PRESET = REPO / "experiments" / "paper_data" / "preset.toml"
BEHAVIOUR_ROWS = 5  # the `cpu` mixture's policies, each evaluated on the test seeds
ENCODE_SHARDS = 30  # `ldt encode --tasks 30`: ~10 episodes a shard


def stages(costs: dict, collect_s: float | None = None, preset: Path = PRESET) -> list[tuple[str, list[float]]]:
    """The study of `preset` (paper-data's by default) as stages of independent cells, CPU-seconds each.

    The method cells are ldt.benchmark.study.cell_estimates (measured per-update and per-env-step costs); the data
    stage is the measured one (`data_stages_s`: PPO, collect, VAE, encode; `data_cpu_s`), its collect split into one
    cell per episode (`collect_s` overrides the per-episode cost, e.g. from bench_engine.json), encode into shards.
    """
    from ldt.benchmark.study import cell_estimates, load_study

    study = load_study(preset)
    est = cell_estimates(study, costs, behaviour=[f"behaviour{i}" for i in range(BEHAVIOUR_ROWS)])
    data = costs["data_stages_s"]
    # collect's CPU: the data stage's measured CPU-seconds less the one-thread stages' walls (~their CPU time)
    others = data["train-policy"] + data["train-vae"] + data["encode"]
    per_episode = collect_s if collect_s is not None else (costs["data_cpu_s"] - others) / study.episodes
    by = lambda prefix: [v for c, v in est.items() if c.startswith(prefix)]  # noqa: E731
    evals = by(("eval/", "more/"))  # more/: the second draw of tests
    return [("train-policy (one task)", [data["train-policy"]]),
            ("collect (one task per episode)", [per_episode] * study.episodes),
            ("train-vae (one task)", [data["train-vae"]]),
            (f"encode ({ENCODE_SHARDS} shards)", [data["encode"] / ENCODE_SHARDS] * ENCODE_SHARDS),
            ("train", by("train/")), ("select-checkpoint", by("select/")), ("select-target", by("target/")),
            ("eval (methods and behaviour rows, both draws of test seeds)", evals)]


def project(nodes: int, slots: int, plan: list[tuple[str, list[float]]], overhead_s: float) -> float:
    total = 0.0
    for _, cells in plan:
        waves = math.ceil(len(cells) / (nodes * slots))
        total += max(max(cells), sum(cells) / (nodes * slots)) + waves * overhead_s
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", type=Path, default=None, help="bench_engine.json: collect s/episode + task overhead")
    ap.add_argument("--slots", type=int, default=2, help="cells at once per node")
    ap.add_argument("--costs", type=Path, default=COSTS, help="scripts/study_costs.py's measured costs")
    ap.add_argument("--preset", type=Path, default=PRESET, help="the study's preset.toml (default: paper-data's)")
    args = ap.parse_args()
    collect_s, overhead_s = None, 2.9  # a wave's own start (docs/engine.md); collect: the study's measured one
    if args.bench:
        b = json.loads(args.bench.read_text())
        steps = int(b["settings"]["command"].split("--max-steps")[1].split()[0])
        w = b["summary"]["collect"]["wall_s"]
        episodes = int(b["settings"]["command"].split("--episodes")[1].split()[0])
        collect_s = w["pool-w1"]["median"] / episodes * 1000 / steps  # per 1000-frame episode, start-up included
        overhead_s = max(0.0, w["engine-w1"]["median"] - w["pool-w1"]["median"]) / 2  # per task (2 tasks)
    plan = stages(json.loads(args.costs.read_text()), collect_s, args.preset)
    print(f"collect {plan[1][1][0]:.1f} s per 1000-frame episode; engine overhead {overhead_s:.1f} s per task wave")
    print("| stage | cells | cell-seconds | longest cell (s) |\n|---|---|---|---|")
    for name, cells in plan:
        print(f"| {name} | {len(cells)} | {sum(cells):,.0f} | {max(cells):,.0f} |")
    print("\n| nodes | projected wall (h) | speed-up vs 1 node |\n|---|---|---|")
    one = project(1, args.slots, plan, overhead_s)
    for n in (1, 8, 64):
        t = project(n, args.slots, plan, overhead_s)
        print(f"| {n} | {t / 3600:.2f} | {one / t:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
