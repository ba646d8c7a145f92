"""Exploratory: one-step (teacher-forced: real latents) predicted reward summed over the same windows as replay.py."""
import sys
import numpy as np, torch
torch.set_num_threads(1)
from ldt.evaluation.dream import load_world_model, _dream_data, PREFIX
from ldt.evaluation.world_report import one_step, replayed_returns
wm, _ = load_world_model(sys.argv[1])
data = _dream_data(str(wm.config.dataset["repo_id"]))
hold = [int(e) for e in wm.config.holdout_episodes]
rows = data.rows_of(hold)
step = one_step(wm, data, rows)
pr = dict(zip(rows.tolist(), step["reward"].tolist()))
for h in (50, 200):
    p, r = [], []
    for e in hold:
        er = data.rows_of([e])
        if len(er) < PREFIX + h: continue
        w = er[PREFIX:PREFIX + h]
        p.append(sum(pr[i] for i in w)); r.append(float(data.r[w].sum()))
    p, r = np.array(p), np.array(r)
    print("teacher-forced h", h, "n", len(p), "pred", p.mean().round(1), "real", r.mean().round(1), "corr", np.corrcoef(p, r)[0, 1].round(3))
print("replayed", replayed_returns(wm, data, hold))
