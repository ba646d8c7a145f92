"""Give a world model trained before dream_starts.safetensors existed its starts (what train-world-model now writes)."""
import sys
from ldt.evaluation.dream import PREFIX, _dream_data, load_world_model
from ldt.evaluation.dream_starts import save_starts
wm, root = load_world_model(sys.argv[1])
print(save_starts(root, _dream_data(str(wm.config.dataset["repo_id"])), wm.config.holdout_episodes, PREFIX), "episodes")
