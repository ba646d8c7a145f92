"""The `cpu` reproduction before and after issue 14's speed-ups, side by side: wall and CPU time, and its table.

    python scripts/bench_reproduce.py --data runs/bench-cpu/data --out runs/bench-repro [--preset cpu]
    python scripts/bench_reproduce.py --out runs/bench-repro --report-only

"before" is `ldt reproduce --precision fp32 --envs-per-worker 1` (every torch stage in float32, evaluation one
episode at a time per worker: what the code did before bf16 and batched evaluation), "after" is the default
`ldt reproduce`. Both run the same preset from the same online policy and raw dataset, copied from `--data` (a
finished `ldt reproduce --data-only` folder, e.g. a benchmark's data stage): those two stages do not depend on
either setting, so they are run once, not twice. The two variants run **at the same time**, each in its own
process, so load from anything else on the machine hits both alike; each one's CPU seconds (its process tree's,
from wait4) are reported beside its wall time, since whichever finishes first leaves the other a freer machine.
Killed, the same command resumes both (`ldt reproduce` skips finished stages; a resumed variant's times then
cover only this run, and the report says so). Writes OUT/bench_reproduce.md and .json: per-stage seconds,
wall, CPU and their ratios, and the two results tables' rows side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

VARIANTS = {"before": ["--precision", "fp32", "--envs-per-worker", "1"], "after": []}
SHARED_STAGES = ("train-policy-0", "collect")  # copied from --data: independent of precision and batching


def prepare(data: Path, out: Path, preset: str) -> None:
    """OUT/VARIANT with the shared stages' outputs copied in and marked done in its reproduce.json."""
    stages = json.loads((data / "reproduce.json").read_text())
    if stages["preset"] != preset:
        raise SystemExit(f"--data {data} holds a '{stages['preset']}' reproduction, not '{preset}'")
    missing = [s for s in SHARED_STAGES if s not in stages["done"]]
    if missing:
        raise SystemExit(f"--data {data}: stages {missing} are not finished there")
    for v in VARIANTS:
        root = out / v
        if (root / "reproduce.json").exists():
            continue  # prepared by an earlier run: resumed as it stands
        root.mkdir(parents=True, exist_ok=True)
        for name in ("ppo-0", "raw"):
            shutil.copytree(data / name, root / name, symlinks=True)
        done = {s: stages["done"][s] for s in SHARED_STAGES}
        (root / "reproduce.json").write_text(json.dumps({"preset": preset, "done": done}, indent=2) + "\n")


def run_both(out: Path, preset: str, workers: int) -> None:
    procs = {}
    for v, extra in VARIANTS.items():
        if (out / v / "results.md").exists():
            continue
        argv = [sys.executable, "-m", "ldt.cli.main", "reproduce", "--preset", preset, "--out", str(out / v),
                "--workers", str(workers), *extra]
        # a variant that already finished a stage of its own (an interrupted earlier run) is timed only in part
        done = json.loads((out / v / "reproduce.json").read_text())["done"]
        resumed = any(stage not in SHARED_STAGES for stage in done)
        log = open(out / f"{v}.log", "a")
        procs[v] = (subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT), time.perf_counter(), log, resumed)
        print(f"[bench_reproduce] {v}: {' '.join(argv[1:])} (log {out / f'{v}.log'})", flush=True)
    while procs:
        pid, status, ru = os.wait4(-1, 0)
        v = next(k for k, (p, *_) in procs.items() if p.pid == pid)
        _, t0, log, resumed = procs.pop(v)
        log.close()
        rc = os.waitstatus_to_exitcode(status)
        timing = {"rc": rc, "wall_s": round(time.perf_counter() - t0, 1),
                  "cpu_s": round(ru.ru_utime + ru.ru_stime, 1), "resumed": resumed}
        (out / f"{v}.timing.json").write_text(json.dumps(timing, indent=2) + "\n")
        print(f"[bench_reproduce] {v}: exit {rc}, {timing['wall_s'] / 60:.1f} min wall, "
              f"{timing['cpu_s'] / 60:.1f} min CPU", flush=True)
        if rc != 0:
            for proc, *_ in procs.values():  # the comparison is void: do not leave the other running
                proc.terminate()
                proc.wait()
            raise SystemExit(f"{v} failed (exit {rc}); see {out / f'{v}.log'}, rerun to resume")


def _rows(root: Path) -> dict[str, str]:
    """policy -> 'mean ± std' cell of the results table of the reproduction in `root` (its own folder, where a
    policy's name holds it, written OUT, so the two variants' rows share keys)."""
    rows = {}
    for line in (root / "results.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and "±" in cells[2] and cells[0] != "policy":
            name, _, target = cells[0].partition(" (")  # "dt (target return 640)": the target goes with the value
            rows[_local(name, root)] = cells[2] + (f" ({target}" if target else "")
    return rows


def _local(name: str, root: Path) -> str:
    return name.replace(str(root.resolve()), "OUT")


def report(out: Path) -> dict:
    timing = {v: json.loads((out / f"{v}.timing.json").read_text()) for v in VARIANTS}
    stages = {v: {_local(k, out / v): t for k, t in json.loads((out / v / "reproduce.json").read_text())["done"].items()}
              for v in VARIANTS}
    names = [s for s in stages["after"] if s not in SHARED_STAGES]
    lines = ["# The `cpu` reproduction before / after (bf16 + batched evaluation)", "",
             "before: `ldt reproduce --precision fp32 --envs-per-worker 1`; after: `ldt reproduce` (defaults); "
             f"both at once on this machine, shared stages ({', '.join(SHARED_STAGES)}) copied from one run.", "",
             "| stage | before s | after s | before / after |", "|---|---|---|---|"]
    for s in names:
        b, a = stages["before"].get(s, {}).get("seconds"), stages["after"][s]["seconds"]
        lines.append(f"| {s} | {b} | {a} | {b / a:.2f}× |" if b and a else f"| {s} | {b} | {a} | – |")
    tb, ta = timing["before"], timing["after"]
    lines += [f"| **all (wall)** | {tb['wall_s']} | {ta['wall_s']} | {tb['wall_s'] / ta['wall_s']:.2f}× |",
              f"| **all (CPU, process tree)** | {tb['cpu_s']} | {ta['cpu_s']} | {tb['cpu_s'] / ta['cpu_s']:.2f}× |"]
    if tb["resumed"] or ta["resumed"]:
        lines.append("\n(resumed: a variant's wall and CPU cover its last run only)")
    rb, ra = _rows(out / "before"), _rows(out / "after")
    lines += ["", "| policy | before: return mean ± std | after |", "|---|---|---|"]
    lines += [f"| {k} | {rb[k]} | {ra.get(k, '–')} |" for k in rb]
    text = "\n".join(lines) + "\n"
    (out / "bench_reproduce.md").write_text(text)
    result = {"timing": timing, "stages": stages, "rows": {"before": rb, "after": ra}}
    (out / "bench_reproduce.json").write_text(json.dumps(result, indent=2) + "\n")
    print(text)
    return result


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, help="a finished `ldt reproduce --data-only` folder of the same preset")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--workers", type=int, default=2, help="ldt reproduce --workers of each variant")
    p.add_argument("--report-only", action="store_true", help="only write the report of finished variants")
    args = p.parse_args(argv)
    if not args.report_only:
        if args.data is None and not all((args.out / v / "reproduce.json").exists() for v in VARIANTS):
            p.error("--data is needed to prepare the variants")
        if args.data is not None:
            prepare(args.data, args.out, args.preset)
        run_both(args.out, args.preset, args.workers)
    return report(args.out)


if __name__ == "__main__":
    main()
