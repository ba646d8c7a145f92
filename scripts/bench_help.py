"""How long `ldt --help`, `ldt VERB --help` and a refused `--device` take, as a user meets them (a fresh process
each time).

    python scripts/bench_help.py [--repeats 5] [--verbs train,train-vae]

Each run is timed beside a baseline in the same loop, `python -c "import argparse"` (the interpreter's own start),
interleaved so that machine load hits both alike. Prints, per command, the median wall seconds with its spread
(min-max) and the ratio to the baseline's median; the target is <= 1 s for every help, and < 5 s for `--device
cuda` refused on a machine without CUDA (or `cuda:99` where there is one), one line and exit 2, before any work.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time


# the torch verbs, with what they need to parse; each is refused at `--device`
DEVICE_VERBS = {"train": ["train", "dt", "--dataset", "d", "--out", "o"], "train-vae": ["train-vae", "--dataset", "d",
                "--out", "o"], "encode": ["encode", "--dataset", "d", "--vae", "v", "--out", "o"],
                "eval": ["eval", "--policy", "random"], "select-target": ["select-target", "--policy", "p",
                "--candidates", "1"], "select-checkpoint": ["select-checkpoint", "--policy", "p"],
                "train-world-model": ["train-world-model", "--dataset", "d", "--out", "o"]}


def _time(argv: list[str], rc: int = 0) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if res.returncode != rc:
        raise SystemExit(f"{' '.join(argv)}: exit {res.returncode}, expected {rc}")
    return time.perf_counter() - t0


def main() -> int:
    from ldt.cli.main import VERBS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--verbs", default=",".join(VERBS), help="comma-separated verbs (default: all)")
    args = parser.parse_args()
    import glob

    verbs = [v for v in args.verbs.split(",") if v]
    absent = "cuda" if not glob.glob("/dev/nvidia[0-9]*") else "cuda:99"
    commands = ({"ldt --help": (["--help"], 0)} | {f"ldt {v} --help": ([v, "--help"], 0) for v in verbs}
                | {f"ldt {v} --device {absent}": ([*DEVICE_VERBS[v], "--device", absent], 2)
                   for v in verbs if v in DEVICE_VERBS})
    base_cmd = [sys.executable, "-c", "import argparse"]
    times: dict[str, list[float]] = {name: [] for name in commands}
    base: list[float] = []
    for _ in range(args.repeats):
        for name, (argv, rc) in commands.items():
            base.append(_time(base_cmd))
            times[name].append(_time([sys.executable, "-m", "ldt", *argv], rc))
    b = statistics.median(base)
    print(f"baseline (python start): median {b:.3f} s [{min(base):.3f}, {max(base):.3f}] over {len(base)} runs")
    worst = 0.0
    for name, ts in times.items():
        m = statistics.median(ts)
        worst = max(worst, m)
        limit = 5.0 if "--device" in name else 1.0
        print(f"{name:32s} median {m:.3f} s [{min(ts):.3f}, {max(ts):.3f}]  {m / b:5.1f}x baseline"
              f"{'' if m <= limit else f'  OVER {limit:g} s'}")
    print(f"slowest median: {worst:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
