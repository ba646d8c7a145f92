"""Return of `pursuit:skill=S` over seeds, per skill level: the README's skill table.

    python scripts/pursuit_skill_table.py [--seeds 10] [--levels 0,0.25,0.5,0.75,1] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp

import numpy as np


def episode_return(job: tuple[float, int]) -> tuple[float, int, float]:
    import ldt  # noqa: F401  (registers the fast env in a spawned worker)
    from ldt.collect.recording import run_episode
    from ldt.env.factory import make_env
    from ldt.policies import make_policy

    skill, seed = job
    ep = run_episode(make_env(), make_policy(f"pursuit:skill={skill:g}"), seed)
    return skill, seed, ep["return"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--levels", default="0,0.25,0.5,0.75,1")
    ap.add_argument("--first-seed", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    levels = [float(x) for x in args.levels.split(",")]
    jobs = [(s, args.first_seed + k) for s in levels for k in range(args.seeds)]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        results = pool.map(episode_return, jobs)
    print("| skill | episodes | return mean ± std | min | max |\n|---|---|---|---|---|")
    for s in levels:
        r = np.array([ret for sk, _, ret in results if sk == s])
        print(f"| {s:g} | {len(r)} | {r.mean():.1f} ± {r.std():.1f} | {r.min():.1f} | {r.max():.1f} |")


if __name__ == "__main__":
    main()
