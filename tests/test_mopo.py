"""Issue 38 item 5: `ldt train mopo`, an actor-critic on real transitions and on its own policy's short rollouts in a
world model, their rewards penalised by the ensemble's disagreement (MOPO); it saves, resumes, and acts in a dream."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch
from test_world_model import linear_world, train_tiny_world_model

from ldt.cli.main import main
from ldt.data.contracts import folder_hash


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    base = tmp_path_factory.mktemp("mopo")
    data = linear_world(base / "lat")
    return base, data, train_tiny_world_model(data, base / "wm", 400)


def test_mopo_trains_on_its_rollouts_records_the_world_model_and_acts_in_a_dream(world, tmp_path):
    from ldt.models.peers.modeling_peers import PeerModel

    base, data, wm = world
    ck = tmp_path / "mopo"
    assert main(["train", "mopo", "--dataset", str(data), "--world-model", str(wm), "--out", str(ck),
                 "--preset", "tiny", "--steps", "30", "--seed", "2", "--uncertainty-penalty", "2"]) == 0
    cfg = json.loads((ck / "config.json").read_text())
    assert cfg["model_type"] == "mopo" and cfg["base"] == "sac" and cfg["uncertainty_penalty"] == 2.0
    # the world model is an input like the dataset: by absolute path and content, so the checkpoint travels
    assert cfg["world_model"] == {"repo_id": str(wm.resolve()), "revision": None, "hash": folder_hash(wm),
                                  "local": True}
    assert cfg["rollouts"] == 16 and cfg["rollout_horizon"] == 3 and cfg["rollout_every"] == 10
    # rounds at steps 0, 10 and 20; the buffer keeps the last `retain` (2): 16 dreams of at most 3 steps each
    with np.load(ck / "training_state" / "model_buffer.npz") as z:
        rounds = sorted({name.split("_")[0] for name in z.files if name != "step"})
        assert rounds == ["0", "1"] and int(z["step"]) == 30
        for r in rounds:
            n = len(z[f"{r}_obs"])
            assert 16 <= n <= 48 and z[f"{r}_next"].shape == (n, 4) and z[f"{r}_act"].shape == (n, 3)
            assert np.all(z[f"{r}_act"][:, 0] >= -1) and np.all(z[f"{r}_act"][:, 1:] >= 0)
    with open(ck / "training_state" / "state.pkl", "rb") as f:  # the loss curve carries the dreams' reward and penalty
        last = pickle.load(f)["history"][-1][1]
    assert last["dream_penalty"] > 0 and np.isfinite(last["dream_reward"]) and "critic_loss" in last
    policy = PeerModel.from_pretrained(ck)
    acts = policy.act({"states": torch.zeros(5, 1, 4)}).numpy()
    assert acts.shape == (5, 3) and np.all(np.isfinite(acts))
    out = tmp_path / "dream.json"
    assert main(["eval", "--policy", str(ck), "--world-model", str(wm), "--episodes", "4", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["episodes"] == 4 and all(np.isfinite(res["returns"]))


def test_the_penalty_is_lambda_times_the_reward_spread_times_the_disagreement(world):
    """The same dreams (same RNG) at lambda 0, 1 and 3: states and actions alike, rewards lower by lambda x the
    same per-step amount, which is the real rewards' std times the ensemble's disagreement (never negative)."""
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import load_world_model
    from ldt.models.peers.modeling_peers import make_algo
    from ldt.training.mopo import ModelRollouts
    from ldt.training.peers import build_config

    _, data, wm_dir = world
    episodes = LatentEpisodes.load(str(data))
    wm, _ = load_world_model(str(wm_dir))
    rounds = {}
    for lam in (0.0, 1.0, 3.0):
        config = build_config("mopo", episodes, "tiny", {"uncertainty_penalty": lam, "rollouts": 32})
        config.encoder = dict(wm.config.encoder)
        algo = make_algo(config)
        np.random.seed(0)
        torch.manual_seed(0)
        algo.create_impl((config.obs_dim,), 3)
        rollouts = ModelRollouts(config, wm, episodes)
        stats = rollouts.roll(algo)
        rounds[lam] = (rollouts.buffer(), stats)
    b0, b1, b3 = (rounds[k][0] for k in (0.0, 1.0, 3.0))
    for key in ("obs", "act", "next", "term"):
        np.testing.assert_array_equal(b0[key], b1[key])
        np.testing.assert_array_equal(b0[key], b3[key])
    per_step = b0["rew"] - b1["rew"]
    assert np.all(per_step >= 0) and per_step.mean() > 0
    np.testing.assert_allclose(b0["rew"] - b3["rew"], 3 * per_step, rtol=1e-4, atol=1e-6)
    assert rounds[1.0][1]["dream_penalty"] == pytest.approx(float(per_step.mean()), rel=1e-4)
    assert rounds[0.0][1]["dream_penalty"] == 0.0


def test_a_resumed_mopo_run_continues_exactly_where_it_stopped(world, tmp_path, capsys):
    from ldt.models.peers.modeling_peers import PeerModel

    _, data, wm = world
    straight, split = tmp_path / "straight", tmp_path / "split"
    common = ["--dataset", str(data), "--world-model", str(wm), "--preset", "tiny", "--seed", "1"]
    assert main(["train", "mopo", *common, "--out", str(straight), "--steps", "25"]) == 0
    assert main(["train", "mopo", *common, "--out", str(split), "--steps", "15"]) == 0
    # the resumed run reads its world model from its own record
    assert main(["train", "mopo", "--dataset", str(data), "--out", str(split), "--resume", "--steps", "25"]) == 0
    a, b = PeerModel.from_pretrained(straight), PeerModel.from_pretrained(split)
    for (name, p), (_, q) in zip(a.networks.state_dict().items(), b.networks.state_dict().items()):
        assert torch.equal(p, q), name
    # a buffer from another step than the training state's (a kill between the two saves) is refused by name
    buffer = split / "training_state" / "model_buffer.npz"
    with np.load(buffer) as z:
        arrays = {k: z[k] for k in z.files}
    good = buffer.read_bytes()
    np.savez(open(buffer, "wb"), **{**arrays, "step": np.int64(15)})
    assert main(["train", "mopo", *common, "--out", str(split), "--resume", "--steps", "30"]) == 2
    assert "saved at step 15, the training state at step 25" in capsys.readouterr().err
    buffer.write_bytes(good)
    # given again, the same world model is accepted; another one (another training of it) is refused by name
    assert main(["train", "mopo", *common, "--out", str(split), "--resume", "--steps", "30"]) == 0
    other = tmp_path / "wm-other"
    assert main(["train-world-model", "--dataset", str(data), "--out", str(other), "--preset", "tiny", "--steps", "20",
                 "--hidden-size", "64", "--horizon", "3", "--threads", "1"]) == 0
    assert main(["train", "mopo", "--dataset", str(data), "--world-model", str(other), "--out", str(split),
                 "--resume", "--steps", "35"]) == 2
    assert "world_model" in capsys.readouterr().err


def test_mopo_flags_are_refused_where_they_cannot_apply(world, tmp_path, capsys):
    base, data, wm = world
    assert main(["train", "mopo", "--dataset", str(data), "--out", str(tmp_path / "a"), "--preset", "tiny"]) == 2
    assert "mopo needs --world-model" in capsys.readouterr().err
    assert main(["train", "iql", "--dataset", str(data), "--world-model", str(wm), "--out", str(tmp_path / "b"),
                 "--preset", "tiny"]) == 2
    assert "--world-model: only mopo rolls its policy out" in capsys.readouterr().err
    assert main(["train", "td3bc", "--dataset", str(data), "--real-ratio", "0.3", "--out", str(tmp_path / "c"),
                 "--preset", "tiny"]) == 2
    assert "--real-ratio: only mopo" in capsys.readouterr().err
    assert main(["train", "mopo", "--dataset", str(data), "--world-model", str(wm), "--context", "4",
                 "--out", str(tmp_path / "d"), "--preset", "tiny"]) == 2
    assert "mopo acts on the current latent only" in capsys.readouterr().err
    # latents of another encoder than the world model's: refused before any update, nothing written
    other = linear_world(tmp_path / "other", episodes=6, encoder={"repo_id": "local/vae-other", "hash": "e" * 64})
    assert main(["train", "mopo", "--dataset", str(other), "--world-model", str(wm), "--out", str(tmp_path / "e"),
                 "--preset", "tiny"]) == 2
    assert "dreams in those of" in capsys.readouterr().err
    assert not (tmp_path / "e" / "config.json").exists()


@pytest.mark.slow
def test_mopo_finds_the_rewards_lever_the_data_only_samples(world, tmp_path):
    """In the linear world the reward z0 + z1 rises with gas (B[1, 1] = 0.2), and the behaviour's gas is uniform on
    [0, 1] (mean 0.5). Imitation stays at 0.5; a critic sees the lever, and SAC on real and dreamt transitions ends
    with its gas near full. (SAC on the real data alone could find it too: this checks that mopo learns; the
    penalty and buffer tests above check what its dreams are.)
    (Its steering also goes to full, which in the real dynamics ends episodes early: the tiny world model gives
    termination a probability of ~0.1, so the dream rewards what the env ends. A world model that misses an event
    teaches a learner in it to walk into it; the penalty only covers where its members disagree.)"""
    from ldt.data.windows import LatentEpisodes
    from ldt.models.peers.modeling_peers import PeerModel
    from ldt.training.peers import train

    _, data, wm = world
    ck = train("mopo", str(data), tmp_path / "ck", preset="tiny", progress=False, world_model=str(wm),
               overrides={"steps": 600, "batch_size": 128, "hidden_size": 64, "n_layer": 2, "lr": 1e-3,
                          "log_every": 100, "save_every": 600, "rollouts": 256, "rollout_every": 100,
                          "rollout_horizon": 5, "retain": 5})
    episodes = LatentEpisodes.load(str(data))
    gas_data = float(episodes.actions[:, 1].mean())
    gas = PeerModel.from_pretrained(ck).act({"states": torch.from_numpy(episodes.states[:, None])}).numpy()[:, 1]
    assert abs(gas_data - 0.5) < 0.05 and gas.mean() > 0.8, (gas_data, gas.mean())
