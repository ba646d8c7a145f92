"""Exploratory: each imagined variant against bc-10% alone on the same 30 test tracks, over the training seeds that
finished, with ldt's two-level bootstrap (training seeds, then tracks: ldt.benchmark.contrasts)."""
import json
from pathlib import Path
import numpy as np
from ldt.benchmark.contrasts import contrast

def row(*files):
    got = [json.load(open(f)) for f in files if Path(f).is_file()]
    return got
base = row("/work/runs/pilot/test_bc10.json", "test_bc10-s1.json", "test_bc10-s2.json")
variants = {"v1 (dt + bc-10% dreams, every start)": row("test_bc10_img_h50.json"),
            "v2 (bc-10% dreams, top-10% starts)": row("test_bc10_img_top10.json", "test_bc10-img-top10-s1.json", "test_bc10-img-top10-s2.json"),
            "v2 without the filter (--keep-all)": row("test_bc10-img-top10-all.json")}
seeds = base[0]["seeds"]
b = np.array([r["returns"] for r in base])
print(f"bc-10%: {len(base)} seed(s), means {[round(float(np.mean(r['returns'])), 1) for r in base]}")
for name, rs in variants.items():
    if not rs:
        continue
    assert all(r["seeds"] == seeds for r in rs + base)
    a = np.array([r["returns"] for r in rs])
    c, _ = contrast(name, a, b)
    print(f"{name}: {len(rs)} seed(s), means {[round(float(x), 1) for x in a.mean(1)]}; minus bc-10% "
          f"{c.estimate:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] (two-level, {c.seeds} seeds x {c.test_seeds} tracks)")
