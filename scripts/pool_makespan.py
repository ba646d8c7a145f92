"""A study's wall time on W workers under waves against one pool (ldt.benchmark.pool), chunk by chunk, from its
per-cell CPU estimates: a planning figure, not a timing (both sides are the same simulation of the same costs).

    python scripts/pool_makespan.py --preset paper-claim [--workers 2] [--costs docs/results/paper_data/costs.json]

Waves: each wave's cells heaviest first (by weight, as `ldt benchmark` orders them) to the next free worker, the
next wave after the last cell of this one. Pool: the ranks in pool_order's order, each to the next free worker,
starting once its dependencies have finished (a worker waits as the pool's tasks do).
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FACTS = {"frames": 302_976, "seeds": list(range(303)), "best_return": 900.0,
         "behaviour": ["pursuit:skill=0.7", "random"], "raw": "/data/raw"}


def fifo(order: list, workers: int, cost, start: float = 0.0, done: dict | None = None) -> tuple[float, dict]:
    """Cells in `order` to the next free worker, each from when its dependencies in `done` have finished."""
    free, done = [start] * workers, dict(done or {})
    for c in order:
        w = min(range(workers), key=free.__getitem__)
        begin = max([free[w], *(done[d] for d in c.deps if d in done)])
        done[c.id] = free[w] = begin + cost(c)
    return max([start, *free]), done


def main(argv: list[str] | None = None) -> int:
    from ldt.benchmark.cells import Ledger, waves
    from ldt.benchmark.pool import pool_order
    from ldt.benchmark.study import cell_estimates, find_study, plan_study
    from ldt.benchmark.study_run import _chunks, read_costs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper-claim")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--costs", type=Path, default=ROOT / "docs" / "results" / "paper_data" / "costs.json")
    args = ap.parse_args(argv)
    study = find_study(args.preset)
    est = cell_estimates(study, read_costs(args.costs, study), FACTS["behaviour"])
    cells = plan_study(Path("/OUT"), study, FACTS, Path("/OUT/data/latent"), 1)
    cost = lambda c: est.get(c.id, 0.0)  # noqa: E731  (cells the estimate has no cost for: none of a table's)
    nobody = Ledger(Path("/nonexistent-ledger"))
    totals = [0.0, 0.0, 0.0]
    print(f"{study.name}, {args.workers} workers: chunk | CPU-h | waves h | pool h | pool / waves")
    chains = []
    for i, group in enumerate(_chunks(study, cells, workers=args.workers)):
        t_waves, at_waves = 0.0, {}
        for wave in waves(group, nobody):
            t_waves, ends = fifo(wave, args.workers, cost, start=t_waves)
            at_waves.update(ends)
        t_pool, at_pool = fifo(pool_order(group, args.workers, est), args.workers, cost)
        cpu = sum(map(cost, group))
        totals = [totals[0] + cpu, totals[1] + t_waves, totals[2] + t_pool]
        print(f"  {i:2d} | {cpu / 3600:6.2f} | {t_waves / 3600:6.2f} | {t_pool / 3600:6.2f} | "
              f"{t_pool / t_waves if t_waves else 1:.2f}")
        if not chains and any(c.id.startswith("train/") for c in group):  # the first chunk of chains
            for tag in sorted({"/".join(c.id.split("/")[1:4]) for c in group if c.id.startswith("train/")}):
                mine = [c.id for c in group if f"/{tag}" in f"/{c.id}"]
                chains.append((tag, max(at_waves[k] for k in mine), max(at_pool[k] for k in mine)))
    print(f"  all | {totals[0] / 3600:6.2f} | {totals[1] / 3600:6.2f} | {totals[2] / 3600:6.2f} | "
          f"{totals[2] / totals[1] if totals[1] else 1:.2f}  (ideal: CPU-h / workers = "
          f"{totals[0] / 3600 / args.workers:.2f} h)")
    print("the first chunk's chains finish after (h): chain | waves | pool")
    for tag, a, b in chains:
        print(f"  {tag} | {a / 3600:.2f} | {b / 3600:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
