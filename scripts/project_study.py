"""Projects the wall time of the paper-scale study on 1, 8 and 64 nodes from measured per-cell seconds (docs/engine.md).

    .venv/bin/python scripts/project_study.py [--bench runs/bench-engine/bench_engine.json]

Cost model: the study is stages run in order (collect -> train-vae -> encode -> train -> select -> eval); within
a stage every cell (or shard) is independent. A node runs `slots` cells at once (2: this 2-core machine, one
torch thread per cell, as `ldt benchmark` runs them). A stage then takes max(its longest cell, its total
cell-seconds / (nodes x slots)) plus one engine overhead per wave of tasks; the study is the sum of its stages.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

# per-cell seconds of the `cpu` preset (60 episodes x 1000 frames), two cells at a time on this machine:
# docs/results/bench_reproduce_results.md, "after" column
CPU_PRESET = {"train-vae": 919.9, "encode": 206.9, "train-dt": 1253.4, "train-bc": 932.8, "train-bc-mlp": 113.2,
              "eval-dt": 238.7, "eval-bc": 177.3, "eval-bc-mlp": 198.4}
CPU_EPISODES, PAPER_EPISODES = 60, 303  # the paper's dataset: 303 episodes of 1000 frames
METHODS = {"dt": "dt", "dt-qdt": "dt", "reinformer": "dt", "bc": "bc", "bc-10%": "bc", "bc-mlp": "bc-mlp",
           "iql": "dt", "cql": "dt", "td3bc": "dt"}  # not timed in that run: costed as the DT (an upper bound)
SELECTED = ("dt", "dt-qdt")   # return-conditioned: a target search on validation seeds (4 targets x 5 episodes)
SEEDS, BEHAVIOUR_EVALS = 3, 5


def stages(collect_s_per_episode: float) -> list[tuple[str, list[float]]]:
    scale = PAPER_EPISODES / CPU_EPISODES  # training at a fixed number of passes, encoding: both per frame
    train = [CPU_PRESET[f"train-{METHODS[m]}"] * scale for m in METHODS for _ in range(SEEDS)]
    select = [CPU_PRESET["eval-dt"] for _ in SELECTED for _ in range(SEEDS)]  # 20 episodes, as one eval cell
    evals = [CPU_PRESET[f"eval-{METHODS[m]}"] for m in METHODS for _ in range(SEEDS)]
    evals += [CPU_PRESET["eval-bc"]] * BEHAVIOUR_EVALS
    return [("collect (one task per episode)", [collect_s_per_episode] * PAPER_EPISODES),
            ("train-vae (one task)", [CPU_PRESET["train-vae"] * scale]),
            ("encode (one task per 10 episodes)", [CPU_PRESET["encode"] * scale / (PAPER_EPISODES / 10)]
             * math.ceil(PAPER_EPISODES / 10)),
            ("train", train), ("select-target", select), ("eval", evals)]


def project(nodes: int, slots: int, collect_s: float, overhead_s: float) -> float:
    total = 0.0
    for _, cells in stages(collect_s):
        waves = math.ceil(len(cells) / (nodes * slots))
        total += max(max(cells), sum(cells) / (nodes * slots)) + waves * overhead_s
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", type=Path, default=None, help="bench_engine.json: collect s/episode + task overhead")
    ap.add_argument("--slots", type=int, default=2, help="cells at once per node")
    args = ap.parse_args()
    collect_s, overhead_s = 6.0, 5.0  # without --bench: ~1000 steps at ~200 steps/s + writing; a process start
    if args.bench:
        b = json.loads(args.bench.read_text())
        steps = int(b["settings"]["command"].split("--max-steps")[1].split()[0])
        w = b["summary"]["collect"]["wall_s"]
        episodes = int(b["settings"]["command"].split("--episodes")[1].split()[0])
        collect_s = w["pool-w1"]["median"] / episodes * 1000 / steps  # per 1000-frame episode, start-up included
        overhead_s = max(0.0, w["engine-w1"]["median"] - w["pool-w1"]["median"]) / 2  # per task (2 tasks)
    print(f"collect {collect_s:.1f} s per 1000-frame episode; engine overhead {overhead_s:.1f} s per task wave")
    print("| stage | cells | cell-seconds | longest cell (s) |\n|---|---|---|---|")
    for name, cells in stages(collect_s):
        print(f"| {name} | {len(cells)} | {sum(cells):,.0f} | {max(cells):,.0f} |")
    print("\n| nodes | projected wall (h) | speed-up vs 1 node |\n|---|---|---|")
    one = project(1, args.slots, collect_s, overhead_s)
    for n in (1, 8, 64):
        t = project(n, args.slots, collect_s, overhead_s)
        print(f"| {n} | {t / 3600:.2f} | {one / t:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
