"""d3rlpy peers (IQL, CQL, TD3+BC, d3rlpy's DT) and filtered BC: train, save, load, resume, and `ldt eval` them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from huggingface_hub import ModelCard
import torch
from latent_data import pinned_latent, target_actions, write_latent_dataset

from ldt.cli.main import main
from ldt.data.contracts import folder_hash, sha256_file
from ldt.models.peers import PEER_TYPES
from ldt.data.windows import LatentEpisodes, top_episodes


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    """An untrained tiny VAE and a D=256 latent dataset pinned to it by hash (so `ldt eval` can encode online)."""
    base = tmp_path_factory.mktemp("peers")
    return base, pinned_latent(base, [40, 30, 50, 25])


@pytest.mark.slow
@pytest.mark.parametrize("model_type", PEER_TYPES)
def test_peer_trains_saves_loads_and_is_evaluated_by_ldt_eval(pinned, tmp_path, model_type):
    import d3rlpy

    from ldt.models.peers.modeling_peers import PeerModel

    base, lat = pinned
    ckpt = tmp_path / model_type
    extra = []
    if model_type == "mopo":  # its rollouts need a world model of these latents
        wm = base / "wm"
        if not wm.exists():
            assert main(["train-world-model", "--dataset", str(lat), "--out", str(wm), "--preset", "tiny",
                         "--steps", "20", "--threads", "1"]) == 0
        extra = ["--world-model", str(wm)]
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(ckpt), "--preset", "tiny",
                 "--steps", "6", "--seed", "3", *extra]) == 0
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["model_type"] == model_type and cfg["steps"] == 6 and cfg["seed"] == 3
    assert cfg["dataset"]["repo_id"] and cfg["encoder"]["hash"] == folder_hash(base / "vae")
    assert cfg["train_seeds"] == [1000, 1001, 1002, 1003]
    assert len(cfg["state_mean"]) == len(cfg["state_std"]) == 256
    episodes = LatentEpisodes.load(str(lat))
    np.testing.assert_allclose(cfg["state_mean"], episodes.state_stats()[0], rtol=1e-5, atol=1e-6)
    assert cfg["weights_sha256"] == sha256_file(ckpt / "model.d3")
    # the safetensors weights are in the checkpoint hash: one flipped byte changes it
    weights = ckpt / "model.safetensors"
    before, blob = folder_hash(ckpt), bytearray(weights.read_bytes())
    blob[-1] ^= 0xFF
    weights.write_bytes(bytes(blob))
    assert folder_hash(ckpt) != before
    blob[-1] ^= 0xFF
    weights.write_bytes(bytes(blob))
    assert folder_hash(ckpt) == before
    card = ModelCard.load(ckpt / "README.md")  # the Hub's fields, filled as for every checkpoint
    assert card.data.library_name == "d3rlpy" and card.data.pipeline_tag == "reinforcement-learning"
    assert card.data.license and model_type in card.data.tags and "offline-rl" in card.data.tags
    assert cfg["context"] == (1 if model_type != "d3rlpy-dt" else 8)

    # d3rlpy alone loads the saved algorithm, and ldt's adapter acts exactly as it does
    model = PeerModel.from_pretrained(ckpt)
    raw = d3rlpy.load_learnable(str(ckpt / "model.d3"), device="cpu:0")
    batch = episodes.sample(np.random.default_rng(0), 3, model.config.context, as_torch=True)
    ours = model.act(batch).numpy()
    assert ours.shape == (3, 3) and np.all(np.isfinite(ours))
    assert np.all(ours[:, 0] >= -1) and np.all(ours[:, 1:] >= 0) and np.all(ours <= 1)
    if model_type != "d3rlpy-dt":
        np.testing.assert_allclose(ours, raw.predict(batch["states"][:, -1].numpy()), rtol=1e-5)

    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ckpt), "--episodes", "2", "--max-steps", "12", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["episodes"] == 2 and res["lengths"] == [12, 12]
    assert not set(res["seeds"]) & set(cfg["train_seeds"])


def test_a_corrupt_or_tampered_checkpoint_is_refused(pinned, tmp_path, capsys):
    _, lat = pinned
    ckpt = tmp_path / "td3bc"
    assert main(["train", "td3bc", "--dataset", str(lat), "--out", str(ckpt), "--preset", "tiny", "--steps", "3"]) == 0
    weights = ckpt / "model.safetensors"
    good = weights.read_bytes()
    weights.write_bytes(good[: len(good) // 2])
    assert main(["eval", "--policy", str(ckpt), "--episodes", "1", "--max-steps", "5"]) == 2
    assert "corrupt weights file" in capsys.readouterr().err
    weights.write_bytes(good)
    # d3rlpy's own file is what --resume continues from: a changed one is refused before it is unpickled
    (ckpt / "model.d3").write_bytes((ckpt / "model.d3").read_bytes() + b"x")
    assert main(["train", "td3bc", "--dataset", str(lat), "--out", str(ckpt), "--resume", "--steps", "5"]) == 2
    assert "content differs from the sha256 config.json records" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("model_type", ["iql", "td3bc"])
def test_q_learning_peers_learn_the_behaviour_actions(tmp_path, model_type):
    """On data whose actions are a smooth function of the latent (and rewards are noise), the actor ends far
    below a mean predictor: IQL's advantage-weighted regression, and TD3+BC with a small alpha (BC-dominated)."""
    from ldt.models.peers.modeling_peers import PeerModel
    from ldt.training.peers import train

    lat = write_latent_dataset(tmp_path / "lat", [300, 200, 250, 150], dim=8)
    ckpt = train(model_type, str(lat), tmp_path / "ck", preset="tiny", progress=False,
                 overrides={"steps": 400, "batch_size": 128, "hidden_size": 64, "n_layer": 2, "lr": 1e-3,
                            "log_every": 100, "save_every": 400, **({"alpha": 0.25} if model_type == "td3bc" else {})})
    model = PeerModel.from_pretrained(ckpt)
    rng = np.random.default_rng(5)
    states = rng.normal(size=(512, 8)).astype(np.float32)
    want = target_actions(states)
    pred = model.act({"states": torch.from_numpy(states[:, None])}).numpy()
    mse, base = float(((pred - want) ** 2).mean()), float(((want - want.mean(0)) ** 2).mean())
    assert mse < 0.5 * base, (mse, base)


def test_resume_continues_exactly_where_it_stopped(pinned, tmp_path):
    from ldt.models.peers.modeling_peers import PeerModel

    _, lat = pinned
    straight, split = tmp_path / "straight", tmp_path / "split"
    common = ["--dataset", str(lat), "--preset", "tiny", "--seed", "1"]
    assert main(["train", "iql", *common, "--out", str(straight), "--steps", "16"]) == 0
    assert main(["train", "iql", *common, "--out", str(split), "--steps", "8"]) == 0
    assert main(["train", "iql", "--dataset", str(lat), "--out", str(split), "--resume", "--steps", "16"]) == 0
    a, b = PeerModel.from_pretrained(straight), PeerModel.from_pretrained(split)
    for (name, p), (_, q) in zip(a.networks.state_dict().items(), b.networks.state_dict().items()):
        assert torch.equal(p, q), name
    # without --resume an existing run is refused, naming the flag
    assert main(["train", "iql", *common, "--out", str(split), "--steps", "16"]) == 2


def test_top_episodes_keeps_the_best_share_by_return():
    # episode returns are each episode's first return-to-go: 10, 30, 20, 40 for episodes 0..3
    ep = np.repeat(np.arange(4), 3)
    rtg = np.array([10, 5, 1, 30, 20, 2, 20, 9, 1, 40, 3, 1], np.float32)
    assert top_episodes(ep, rtg, 50).tolist() == [1, 3]
    assert top_episodes(ep, rtg, 10).tolist() == [3]          # at least one episode
    assert top_episodes(ep, rtg, 100).tolist() == [0, 1, 2, 3]
    assert top_episodes(ep, rtg, 51).tolist() == [1, 2, 3]    # ceil(4 * 0.51) = 3
    with pytest.raises(ValueError):
        top_episodes(ep, rtg, 0)


def test_filtered_bc_trains_on_the_top_episodes_and_is_evaluated(pinned, tmp_path):
    _, lat = pinned
    # hand-made returns-to-go (see latent_data): episode e starts at 50 + 100 e, so the best are the last
    hand = write_latent_dataset(tmp_path / "hand", [20, 30, 25, 15], dim=4, hand_made=True)
    kept = LatentEpisodes.load(str(hand), top_percent=50)
    assert sorted(np.unique(kept.episode_index).tolist()) == [2, 3] and kept.num_frames == 40
    assert LatentEpisodes.load(str(hand), top_percent=50).all_seeds == [1000, 1001, 1002, 1003]

    ckpt = tmp_path / "bc10"
    assert main(["train", "bc", "--dataset", str(lat), "--out", str(ckpt), "--preset", "tiny", "--steps", "4",
                 "--top-percent", "25"]) == 0
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["dataset"]["top_percent"] == 25.0 and cfg["train_seeds"] == [1000, 1001, 1002, 1003]
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ckpt), "--episodes", "1", "--max-steps", "8", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["lengths"] == [8]
    assert main(["train", "bc", "--dataset", str(lat), "--out", str(tmp_path / "bad"), "--top-percent", "0"]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("model_type", ["iql", "td3bc"])
def test_history_stacking_learns_what_one_latent_cannot_and_eval_feeds_the_same_stack(tmp_path, model_type):
    """Actions that are a function of the latent 2 steps back: with `--context 3` (a stack of the last 3 latents)
    the actor predicts them, with the current latent alone it cannot; config.json records K, and the evaluation
    window (left-padded, masked, oldest first) gives d3rlpy exactly the stack its training picker built."""
    from ldt.models.peers.data import mdp_columns
    from ldt.models.peers.modeling_peers import PeerModel
    from ldt.training.peers import train

    lat = write_latent_dataset(tmp_path / "lat", [300, 200, 250, 150], dim=6, lag=2)
    mse = {}
    for k in (1, 3):
        ckpt = train(model_type, str(lat), tmp_path / f"k{k}", preset="tiny", progress=False,
                     overrides={"steps": 500, "batch_size": 128, "hidden_size": 64, "n_layer": 2, "lr": 1e-3,
                                "context": k, "log_every": 100, "save_every": 500,
                                **({"alpha": 0.25} if model_type == "td3bc" else {})})
        assert json.loads((ckpt / "config.json").read_text())["context"] == k
        model = PeerModel.from_pretrained(ckpt)
        episodes = LatentEpisodes.load(str(lat))
        batch = episodes.sample(np.random.default_rng(1), 512, 3, as_torch=True)  # windows as ldt eval builds them
        states = batch["states"].numpy() * batch["mask"].numpy()[..., None]
        want = target_actions(np.where(batch["mask"].numpy()[:, 0, None], states[:, 0], 0.0))
        pred = model.act(batch).numpy()
        mse[k] = float(((pred - want) ** 2).mean()) / float(((want - want.mean(0)) ** 2).mean())
        # the training picker's stack at one transition == what act() hands d3rlpy for the same step
        data = mdp_columns(episodes).to_mdp_dataset(stack=k)
        t = data.transition_picker(data.episodes[0], 1)  # step 1: one padded slot when k = 3
        window = {"states": torch.from_numpy(np.stack([np.zeros(6, np.float32)] * (3 - 2)
                                                      + [episodes.states[0], episodes.states[1]])[None]),
                  "mask": torch.tensor([[False, True, True]])}
        np.testing.assert_allclose(model.act(window).numpy()[0], model.algo.predict(t.observation[None])[0],
                                   rtol=1e-5, atol=1e-6)
    assert mse[3] < 0.4 and mse[1] > 0.7, mse


@pytest.mark.parametrize("model_type", ["iql", "cql", "td3bc"])
def test_every_q_peer_takes_a_k_latent_history_from_the_command_line_to_ldt_eval(pinned, tmp_path, model_type):
    """`ldt train PEER --context 4`: config.json records K, the networks take 4 x D inputs, and `ldt eval` drives
    the car with the same zero-padded stack (its actions equal d3rlpy's on the stacked vector)."""
    from ldt.models.peers.modeling_peers import PeerModel

    _, lat = pinned
    ckpt = tmp_path / model_type
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(ckpt), "--preset", "tiny", "--steps", "4",
                 "--context", "4"]) == 0
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["context"] == 4 and cfg["state_dim"] == 256
    model = PeerModel.from_pretrained(ckpt)
    assert model.config.obs_dim == 4 * 256
    batch = LatentEpisodes.load(str(lat)).sample(np.random.default_rng(2), 5, 4, as_torch=True)
    stacked = (batch["states"] * batch["mask"][..., None]).reshape(5, -1).numpy()
    np.testing.assert_allclose(model.act(batch).numpy(), model.algo.predict(stacked), rtol=1e-5, atol=1e-6)
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ckpt), "--episodes", "2", "--max-steps", "12", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["lengths"] == [12, 12]
