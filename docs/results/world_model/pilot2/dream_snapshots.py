"""Exploratory: every snapshot of the pilot's dt and bc-10% in a world model's dream (primed prefix), 50 dreams each.
    python dream_snapshots.py WM OUT.json [MAX_STEPS [nostop]]"""
import json, sys, time
from pathlib import Path
import numpy as np, torch
torch.set_num_threads(1)
from ldt.env.factory import DEFAULT_VAL_SEED
from ldt.evaluation.dream import dream_evaluate
wm, out = sys.argv[1], sys.argv[2]
max_steps = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
stop = float("inf") if len(sys.argv) > 4 and sys.argv[4] == "nostop" else None
res = {}
for run in ("dt", "bc10"):
    for snap in sorted((Path("/work/runs/pilot") / run / "snapshots").iterdir()):
        t = time.process_time()
        r = dream_evaluate(str(snap), wm, episodes=50, seed=DEFAULT_VAL_SEED, max_steps=max_steps, stop_uncertainty=stop)
        ended = {k: r["ended_by"].count(k) for k in set(r["ended_by"])}
        res[f"{run}/{snap.name}"] = {"mean": r["mean"], "std": r["std"], "mean_length": float(np.mean(r["lengths"])),
                                      "ended_by": ended, "cpu_s": round(time.process_time() - t, 1)}
        print(run, snap.name, res[f"{run}/{snap.name}"], flush=True)
real = {}
for run in ("dt", "bc10"):
    v = json.load(open(f"/work/runs/pilot/{run}-real.json"))["scores"]
    for k, sc in v.items():
        real[f"{run}/step-{int(k):07d}"] = sc["mean"]
from scipy.stats import spearmanr
keys = sorted(res)
for group in ("dt", "bc10", ""):
    ks = [k for k in keys if k.startswith(group)]
    print("spearman", group or "pooled", round(float(spearmanr([res[k]["mean"] for k in ks], [real[k] for k in ks])[0]), 3))
json.dump({"dream": res, "real_validation": real}, open(out, "w"), indent=1)
