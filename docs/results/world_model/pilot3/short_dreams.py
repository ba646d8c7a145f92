"""Exploratory (issue 38, pilot 3): is a dream a better judge over short segments from many real states than over a
lap from the episode start? Every snapshot of the pilots' bc-10% / dt runs dreams H steps from N starts drawn in the
world model's held-out episodes (the same starts for every snapshot: common random numbers); its score is the mean
dreamt return over those steps. Compared (Spearman) with the snapshots' 10-episode real validation means.

    PYTHONPATH=/work/main python short_dreams.py WM OUT.json [N [H]]
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from ldt.evaluation.dream import DreamBatch, _dream_data, dreaming_policy, load_world_model
from ldt.evaluation.imagine import _starts

torch.set_num_threads(1)
wm_dir, out = sys.argv[1], Path(sys.argv[2])
n = int(sys.argv[3]) if len(sys.argv) > 3 else 200
horizon = int(sys.argv[4]) if len(sys.argv) > 4 else 50
wm, _ = load_world_model(wm_dir)
data = _dream_data(str(wm.config.dataset["repo_id"]))
eps, offsets = _starts(data, list(wm.config.holdout_episodes), n, int(wm.config.history), np.random.default_rng(0))
P, P2 = Path("/work/runs/pilot"), Path("/work/runs/pilot2")
runs = {"dt": (P / "dt", P / "dt-real.json"), "bc10": (P / "bc10", P / "bc10-real.json")}
for name in ("bc10-s1", "bc10-s2", "bc10-img-top10", "bc10-img-top10-s1", "bc10-img-top10-s2", "bc10-img-top10-all",
             "bc10-img-h50"):
    runs[name] = (P2 / name, P2 / name / "validation.json")
res = {}
for name, (run, val) in runs.items():
    real = json.loads(val.read_text())["scores"]
    for snap in sorted((run / "snapshots").iterdir()):
        t = time.process_time()
        policy = dreaming_policy(str(snap), wm)
        dreams = DreamBatch(wm, data, eps, prefix=offsets, max_steps=offsets + horizon)
        before = dreams.returns.copy()
        dreams.prime(policy)
        unc = np.zeros(len(eps))
        while not dreams.done.all():
            live = np.flatnonzero(~dreams.done)
            step = dreams.step(dreams.act(policy))
            policy.observe_batch(live, step["reward"][live])
            unc[live] += step["uncertainty"][live]
        dreamt = dreams.returns - before
        lengths = np.maximum(dreams.steps - offsets, 1)
        step_no = int(snap.name.split("-")[1])
        res[f"{name}/{snap.name}"] = {"dream": float(dreamt.mean()), "real_validation": real[str(step_no)]["mean"],
                                      "mean_dreamt_steps": float((dreams.steps - offsets).mean()),
                                      "mean_uncertainty": float((unc / lengths).mean()),
                                      "stopped_unsure": float(np.mean(dreams.ended_by == "uncertainty")),
                                      "cpu_s": round(time.process_time() - t, 2)}
        print(name, snap.name, res[f"{name}/{snap.name}"], flush=True)
keys = sorted(res)


def rho(ks, score=lambda x: x["dream"]):
    return round(float(spearmanr([score(res[k]) for k in ks], [res[k]["real_validation"] for k in ks])[0]), 3)


# added after the first run's scores were seen (exploratory): does the ensemble's disagreement mark the checkpoints
# that leave the data (and the track)?
summary = {"pooled": rho(keys), "within_run": {r: rho([k for k in keys if k.startswith(r + "/")]) for r in runs},
           "pooled_minus_uncertainty": rho(keys, lambda x: -x["mean_uncertainty"]),
           "pooled_minus_stopped_unsure": rho(keys, lambda x: -x["stopped_unsure"])}
print(json.dumps(summary, indent=1))
out.write_text(json.dumps({"starts": n, "horizon": horizon, "world_model": wm_dir, "summary": summary, "snapshots": res},
                          indent=1) + "\n")
