"""End-to-end `ldt collect` frames/s (into a finished dataset) as a ratio to the stock env's raw step rate.

    python scripts/bench_collect.py                              # reduced: 8 episodes, 2 repeats
    python scripts/bench_collect.py --episodes 60 --repeats 1    # the issue's setting: 60 full-length episodes

Each repeat times the stock CarRacing-v3 stepping alone (no policy, no writing: the "raw" rate) on
the recorded actions of the very episodes `ldt collect` is about to draw (same seeds, same pursuit
driver, so the same track and regime), then `ldt collect --workers W` in a subprocess from start to
a finished, readable dataset, then the stock env again; the ratio divides the collection's frames/s
by the mean of the two stock rates around it, so a change in machine load between repeats moves
both. The stock rate uses one process; collection uses --workers processes (the point: the writer
must not be the bottleneck, so W workers approach W x the fast env's rate).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import ldt  # noqa: F401  (registers ldt/CarRacing-v3)
from ldt.env.factory import draw_seeds
from ldt.collect.recording import run_episode
from ldt.env.factory import make_env
from ldt.policies import make_policy


def record(policy: str, seeds: list[int], max_steps: int | None) -> list[tuple[int, np.ndarray]]:
    """The actions `ldt collect` takes in these episodes (the fast env is pixel- and physics-identical)."""
    env = make_env("exact", max_episode_steps=max_steps)
    pol = make_policy(policy)
    out = [(s, run_episode(env, pol, s)["action"]) for s in seeds]
    env.close()
    return out


def stock_rate(episodes: list[tuple[int, np.ndarray]], max_steps: int | None) -> tuple[float, float]:
    """(steps/s, CPU seconds a step) of gymnasium's own CarRacing-v3 replaying `episodes`, resets included."""
    env = make_env("stock", max_episode_steps=max_steps)
    steps, t, cpu = 0, time.perf_counter(), time.process_time()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            env.step(a)
            steps += 1
    rate, cpu = steps / (time.perf_counter() - t), (time.process_time() - cpu) / steps
    env.close()
    return rate, cpu


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)  # waited-for descendants: collect and its workers
    return r.ru_utime + r.ru_stime


def collect(args, out: Path) -> tuple[int, float, float]:
    cmd = [sys.executable, "-m", "ldt", "collect", "--behaviour", args.policy, "--episodes", str(args.episodes),
           "--workers", str(args.workers), "--seed", str(args.seed), "--out", str(out), *args.collect_args]
    if args.max_steps:
        cmd += ["--max-steps", str(args.max_steps)]
    t, cpu = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    seconds, cpu = time.perf_counter() - t, _children_cpu() - cpu
    if proc.returncode != 0:
        sys.exit(f"`{' '.join(cmd)}` failed:\n{proc.stderr[-2000:]}")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/bench", root=out)  # finished and readable, or this raises
    assert ds.meta.total_episodes == args.episodes
    return int(ds.meta.total_frames), seconds, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="pursuit")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=None, help="default: full-length episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--stock-episodes", type=int, default=2,
                        help="how many of the plan's episodes time the stock env (before and after each run)")
    parser.add_argument("--collect-args", nargs=argparse.REMAINDER, default=[],
                        help="passed on to `ldt collect` (e.g. --publish-every 5)")
    args = parser.parse_args()

    seeds = draw_seeds(args.seed, args.episodes)[: args.stock_episodes]
    episodes = record(args.policy, seeds, args.max_steps)
    stock_rate(episodes[:1], args.max_steps)  # warm-up
    print(f"ldt collect --policy {args.policy} --episodes {args.episodes} --workers {args.workers}"
          f"{' --max-steps ' + str(args.max_steps) if args.max_steps else ''} {' '.join(args.collect_args)}; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    ratios, cpu_ratios = [], []
    for r in range(args.repeats):
        before, cpu_before = stock_rate(episodes, args.max_steps)
        with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
            frames, seconds, cpu = collect(args, Path(tmp) / "raw")
        after, cpu_after = stock_rate(episodes, args.max_steps)
        stock, stock_cpu = (before + after) / 2, (cpu_before + cpu_after) / 2
        rate = frames / seconds
        ratios.append(rate / stock)
        # load-robust companion: what the wall ratio would be if the W workers kept W cores busy throughout
        cpu_ratios.append(args.workers * stock_cpu / (cpu / frames))
        print(f"  repeat {r + 1}/{args.repeats}: collect {frames} frames in {seconds:.1f} s = {rate:.1f} frames/s "
              f"({1e3 * cpu / frames:.2f} CPU ms a frame, all processes); stock raw {before:.1f} / {after:.1f} "
              f"steps/s ({1e3 * stock_cpu:.2f} CPU ms a step); ratio {ratios[-1]:.2f}x, by CPU time "
              f"{cpu_ratios[-1]:.2f}x (load {os.getloadavg()[0]:.1f})")
    for name, values in (("wall clock", ratios), (f"CPU time x {args.workers} cores", cpu_ratios)):
        spread = f"min {min(values):.2f}x, max {max(values):.2f}x" if len(values) > 1 else "one repeat"
        print(f"collect / stock raw ({name}): median {statistics.median(values):.2f}x ({spread})")
    print(json.dumps({"ratios": ratios, "cpu_ratios": cpu_ratios}))


if __name__ == "__main__":
    main()
