"""Give a world model trained before the data's box existed its box (what train-world-model now sets), in place."""
import json, sys
import numpy as np
from ldt.evaluation.dream import _dream_data, load_world_model
from ldt.training.world import data_box
wm, root = load_world_model(sys.argv[1])
data = _dream_data(str(wm.config.dataset["repo_id"]))
rows = data.rows_of(wm.config.holdout_episodes)
train = np.setdiff1d(np.arange(len(data.z)), rows)
box = data_box(data, train, wm.z_mean.numpy(), wm.z_std.numpy())
cfg = json.loads((root / "config.json").read_text())
cfg.update(reward_min=box[0], reward_max=box[1], latent_clip=box[2])
(root / "config.json").write_text(json.dumps(cfg, indent=2))
print("box", box)
