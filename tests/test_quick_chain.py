"""Issue 35: the quick lane's end-to-end check, on the one tiny chain every pytest run builds (tests/conftest.py).

Each stage's output is read back with lerobot's own reader or the checkpoint loader, and the values are the ones the
stage must have written, so a regression anywhere along the chain fails here within the quick lane."""

from __future__ import annotations

import json

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from ldt.cli.main import main
from ldt.data.windows import LatentEpisodes


def test_every_stage_of_the_tiny_chain_wrote_what_the_next_one_reads(tiny_chain):
    raw = LeRobotDataset("local/raw", root=tiny_chain.raw)
    assert raw.meta.total_episodes == 2 and raw.meta.total_frames == 80
    meta = json.loads((tiny_chain.raw / "meta" / "ldt.json").read_text())
    assert [p["spec"] for p in meta["policies"]] == ["pursuit:skill=1", "pursuit:skill=0.3"]
    assert meta["renderer"] == "exact" and "fast_env" not in meta
    rtg = np.asarray(raw.hf_dataset["return_to_go"]).reshape(-1)
    rew = np.asarray(raw.hf_dataset["next.reward"]).reshape(-1)
    first = np.asarray(raw.hf_dataset["episode_index"]) == 0
    np.testing.assert_allclose(rtg[first][0], rew[first].sum(), rtol=1e-5)  # the column is the sum still to come

    episodes = LatentEpisodes.load(str(tiny_chain.latent))
    vae_cfg = json.loads((tiny_chain.vae / "config.json").read_text())
    assert episodes.num_frames == 80 and episodes.num_episodes == 2
    assert episodes.meta["encoder"]["repo_id"] and episodes.latent_dim > 0
    assert vae_cfg["steps"] == 4

    dt = json.loads((tiny_chain.dt / "config.json").read_text())
    assert dt["model_type"] == "dt" and dt["steps"] == 6 and dt["state_dim"] == episodes.latent_dim
    assert dt["encoder"]["hash"] == episodes.meta["encoder"]["hash"]


def test_eval_drives_the_tiny_dt_and_records_every_episode(tiny_chain, tmp_path):
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(tiny_chain.dt), "--episodes", "2", "--max-steps", "20", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["episodes"] == 2 and len(res["returns"]) == 2 and res["lengths"] == [20, 20]
    assert all(np.isfinite(res["returns"])) and res["renderer"] == "exact"
    assert not set(res["seeds"]) & set(LatentEpisodes.load(str(tiny_chain.latent)).all_seeds)
