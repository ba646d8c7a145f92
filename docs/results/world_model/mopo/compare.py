"""Exploratory: MOPO (TD3+BC base) against TD3+BC, the same budget and training seeds, on the same 30 test tracks,
with ldt's two-level bootstrap (training seeds, then tracks: ldt.benchmark.contrasts); and the SAC rows (seed 0).
usage: python compare.py OUT   (run.sh's OUT)"""
import json
import sys
from pathlib import Path

import numpy as np

from ldt.benchmark.contrasts import contrast

out = Path(sys.argv[1])


def row(name):
    files = [out / name / "test.json"] + sorted(out.glob(f"{name}-s*/test.json"))
    return [json.loads(f.read_text()) for f in files if f.is_file()]


base, mopo = row("td3bc"), row("mopo-td3bc")
n = min(len(base), len(mopo))  # paired by training seed
seeds = base[0]["seeds"]
assert all(r["seeds"] == seeds for r in base + mopo + row("mopo") + row("sac-real"))
b, a = np.array([r["returns"] for r in base[:n]]), np.array([r["returns"] for r in mopo[:n]])
c, _ = contrast("mopo-td3bc - td3bc", a, b)
print(f"td3bc: means {[round(float(x), 1) for x in b.mean(1)]}; mopo-td3bc: {[round(float(x), 1) for x in a.mean(1)]}")
print(f"mopo-td3bc minus td3bc {c.estimate:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] (two-level, {c.seeds} seeds x "
      f"{c.test_seeds} tracks)")
for name in ("mopo", "sac-real"):
    for r in row(name):
        print(f"{name} (SAC): {np.mean(r['returns']):.1f} ± {np.std(r['returns']):.1f}")
