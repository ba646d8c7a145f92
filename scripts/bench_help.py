"""How long `ldt --help` and `ldt VERB --help` take, as a user meets them (a fresh process each time).

    python scripts/bench_help.py [--repeats 5] [--verbs train,train-vae]

Each run is timed beside a baseline in the same loop, `python -c "import argparse"` (the interpreter's own start),
interleaved so that machine load hits both alike. Prints, per command, the median wall seconds with its spread
(min-max) and the ratio to the baseline's median; the target is <= 1 s for every command.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time


def _time(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main() -> int:
    from ldt.cli.main import VERBS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--verbs", default=",".join(VERBS), help="comma-separated verbs (default: all)")
    args = parser.parse_args()
    commands = {"ldt --help": []} | {f"ldt {v} --help": [v] for v in args.verbs.split(",") if v}
    base_cmd = [sys.executable, "-c", "import argparse"]
    times: dict[str, list[float]] = {name: [] for name in commands}
    base: list[float] = []
    for _ in range(args.repeats):
        for name, verb in commands.items():
            base.append(_time(base_cmd))
            times[name].append(_time([sys.executable, "-m", "ldt", *verb, "--help"]))
    b = statistics.median(base)
    print(f"baseline (python start): median {b:.3f} s [{min(base):.3f}, {max(base):.3f}] over {len(base)} runs")
    worst = 0.0
    for name, ts in times.items():
        m = statistics.median(ts)
        worst = max(worst, m)
        print(f"{name:32s} median {m:.3f} s [{min(ts):.3f}, {max(ts):.3f}]  {m / b:5.1f}x baseline"
              f"{'' if m <= 1.0 else '  OVER 1 s'}")
    print(f"slowest median: {worst:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
