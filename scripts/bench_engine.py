"""The engine's cost, measured: today's process pool vs datatrove's local executor on the same collect and eval
work, each at 1 and 2 workers, in interleaved rounds of one run; prints ratios with their spread over rounds.

    .venv/bin/python scripts/bench_engine.py --out runs/bench-engine [--rounds 3]

overhead = engine wall / pool wall at the same workers (goal <= 1.10); scaling efficiency = (wall at 1 worker /
wall at 2 workers) / 2. Every variant is one `ldt` process (start-up included: what a user waits for).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

LDT = [sys.executable, "-m", "ldt"]


def variants(episodes: int, steps: int, eval_episodes: int) -> dict[str, list[str]]:
    collect = ["collect", "--behaviour", "pursuit:skill=0.7", "--episodes", str(episodes), "--max-steps", str(steps)]
    evaluate = ["eval", "--policy", "pursuit:skill=0.7", "--episodes", str(eval_episodes), "--max-steps", str(steps)]
    out = {}
    for verb, argv in (("collect", collect), ("eval", evaluate)):
        for w in (1, 2):
            out[f"{verb}-pool-w{w}"] = [*argv, "--workers", str(w)]
            out[f"{verb}-engine-w{w}"] = [*argv, "--tasks", "2", "--workers", str(w)]
    return out


def run_one(name: str, argv: list[str], work: Path) -> dict:
    target = work / (name + (".json" if argv[0] == "eval" else ""))
    for p in (target, target.with_suffix(".png"), work / (target.name + ".shards")):
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([*LDT, *argv, "--out", str(target)], capture_output=True, text=True,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed:\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)  # tree of waited-for children
    return {"wall_s": wall, "cpu_s": cpu}


def spread(xs: list[float]) -> dict:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def summarise(rounds: list[dict]) -> dict:
    out = {}
    for verb in ("collect", "eval"):
        w = {k: [r[f"{verb}-{k}"]["wall_s"] for r in rounds] for k in ("pool-w1", "pool-w2", "engine-w1", "engine-w2")}
        out[verb] = {
            "wall_s": {k: spread(v) for k, v in w.items()},
            "overhead_w1": spread([e / p for e, p in zip(w["engine-w1"], w["pool-w1"])]),
            "overhead_w2": spread([e / p for e, p in zip(w["engine-w2"], w["pool-w2"])]),
            "scaling_efficiency_pool": spread([a / b / 2 for a, b in zip(w["pool-w1"], w["pool-w2"])]),
            "scaling_efficiency_engine": spread([a / b / 2 for a, b in zip(w["engine-w1"], w["engine-w2"])]),
        }
    return out


def markdown(summary: dict, settings: dict) -> str:
    lines = ["# ldt's execution engine: datatrove's local executor vs the process pool", "",
             f"`{settings['command']}`; load average before: {settings['load_before']}; after: "
             f"{settings['load_after']}. Median over {settings['rounds']} interleaved rounds [min, max].", "",
             "| work | pool 1 w (s) | pool 2 w (s) | engine 1 w (s) | engine 2 w (s) | overhead 1 w | overhead 2 w "
             "| scaling eff. pool | scaling eff. engine |", "|---|---|---|---|---|---|---|---|---|"]
    f = lambda s: f"{s['median']:.2f} [{s['min']:.2f}, {s['max']:.2f}]"  # noqa: E731
    for verb, s in summary.items():
        w = s["wall_s"]
        lines.append(f"| {verb} | {w['pool-w1']['median']:.1f} | {w['pool-w2']['median']:.1f} | "
                     f"{w['engine-w1']['median']:.1f} | {w['engine-w2']['median']:.1f} | {f(s['overhead_w1'])} | "
                     f"{f(s['overhead_w2'])} | {f(s['scaling_efficiency_pool'])} | {f(s['scaling_efficiency_engine'])} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=4, help="collect: episodes (2 tasks)")
    ap.add_argument("--eval-episodes", type=int, default=8)
    ap.add_argument("--max-steps", type=int, default=300)
    args = ap.parse_args()
    work = args.out / "work"
    work.mkdir(parents=True, exist_ok=True)
    todo = variants(args.episodes, args.max_steps, args.eval_episodes)
    settings = {"command": " ".join(sys.argv), "rounds": args.rounds, "load_before": os.getloadavg()[0]}
    rounds = []
    names = list(todo)
    for r in range(args.rounds):
        order = names[r % len(names):] + names[:r % len(names)]  # rotated: no variant always runs first
        res = {}
        for name in order:
            res[name] = run_one(name, todo[name], work)
            print(f"round {r} {name}: {res[name]['wall_s']:.1f} s wall, {res[name]['cpu_s']:.1f} s CPU", flush=True)
        rounds.append(res)
    settings["load_after"] = os.getloadavg()[0]
    summary = summarise(rounds)
    (args.out / "bench_engine.json").write_text(json.dumps({"settings": settings, "rounds": rounds,
                                                            "summary": summary}, indent=2))
    md = markdown(summary, settings)
    (args.out / "bench_engine.md").write_text(md)
    print(md)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
