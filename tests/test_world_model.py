"""Issue 38: the world model learns a known latent dynamics (linear + noise) to near its noise floor, with the
reward and termination; its dream follows the gymnasium API; a latent policy is evaluated in it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
import pytest

from ldt.cli.main import main
from ldt.data.contracts import TASK, base_meta, latent_features, return_to_go, write_ldt_meta

D, SIGMA = 4, 0.05
A = np.array([[0.95, 0.1, 0, 0], [-0.1, 0.95, 0, 0], [0, 0, 0.9, 0.2], [0, 0, -0.2, 0.9]], np.float32)
B = np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 0.25], [0.1, 0.1, 0]], np.float32)


def linear_world(root: Path, episodes: int = 40, length: int = 60, seed: int = 0, encoder: dict | None = None) -> Path:
    """z' = A z + B a + N(0, SIGMA²); reward = z[0] + z[1]; the episode terminates once |z[0]| > 1.6 (about half do; else it is
    truncated at `length`), written as an ldt latent dataset through lerobot."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    ds = LeRobotDataset.create("local/linear-world", fps=50, features=latent_features(D), root=root, use_videos=False)
    for e in range(episodes):
        z = rng.normal(scale=0.5, size=D).astype(np.float32)
        zs, acts, rews, term = [], [], [], False
        for _ in range(length):
            a = np.array([rng.uniform(-1, 1), rng.uniform(0, 1), rng.uniform(0, 1) * 0.3], np.float32)
            zs.append(z)
            acts.append(a)
            rews.append(float(z[0] + z[1]))
            z = (A @ z + B @ a + rng.normal(scale=SIGMA, size=D)).astype(np.float32)
            if abs(z[0]) > 1.6:
                term = True
                break
        n, rtg = len(zs), return_to_go(np.array(rews))
        for t in range(n):
            ds.add_frame({"observation.latent": zs[t], "action": acts[t],
                          "next.reward": np.array([rews[t]], np.float32),
                          "next.done": np.array([t == n - 1]), "next.truncated": np.array([t == n - 1 and not term]),
                          "return_to_go": rtg[t:t + 1], "seed": np.array([100 + e], np.int64),
                          "policy_index": np.array([0], np.int64), "task": TASK})
        ds.save_episode()
    ds.finalize()
    write_ldt_meta(root, {**base_meta("latent"), "latent_dim": D,
                          "transform": {"name": "resize_gray", "size": 64, "grayscale": True},
                          "source": {"repo_id": "local/raw-test", "revision": None, "content_hash": "0" * 64},
                          "encoder": encoder or {"repo_id": "local/vae-test", "hash": "f" * 64},
                          "policies": [{"index": 0, "spec": "random"}]})
    return root


def train_tiny_world_model(data: Path, out: Path, steps: int) -> Path:
    """The tests' world model of a linear world (test_imagine's and test_mopo's too): `steps` updates, 64 wide."""
    assert main(["train-world-model", "--dataset", str(data), "--out", str(out), "--preset", "tiny", "--steps",
                 str(steps), "--hidden-size", "64", "--batch-size", "64", "--horizon", "3", "--threads", "1"]) == 0
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    base = tmp_path_factory.mktemp("world")
    data = linear_world(base / "lat")
    return data, train_tiny_world_model(data, base / "wm", 800)


def test_learns_a_linear_dynamics_to_near_its_noise_floor(world):
    _, out = world  # its latents name an encoder that is not here: the card says so instead of drawing frames
    assert json.loads((out / "metrics.json").read_text())["decoded"]["skipped"].startswith(
        "encoder local/vae-test not loaded here: checkpoint 'local/vae-test': no local folder")
    from ldt.data.contracts import read_columns

    data, out = world
    m = json.loads((out / "metrics.json").read_text())
    err = {k: {int(h): v for h, v in e.items()} for k, e in m["open_loop_error"].items()}
    # the one-step noise floor, in the units of the report: SIGMA² over each dimension's variance
    floor = float(np.mean(SIGMA ** 2 / read_columns(data, ["observation.latent"])["observation.latent"].var(0)))
    assert err["model"][1] < 2.0 * floor, (err, floor)
    assert err["model"][1] < 0.5 * err["copy_last"][1] and err["model"][15] < err["copy_last"][15], err
    assert m["reward_correlation"] > 0.95 and m["termination_auroc"] > 0.9 and m["holdout_terminations"] > 0, m
    assert m["cpu_seconds"] > 0 and m["stop_uncertainty"] > 0
    card = (out / "README.md").read_text()
    assert "termination AUROC" in card and (out / "open_loop_error.png").is_file()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["model_type"] == "world-model" and cfg["ensemble"] == 5 and cfg["stop_uncertainty"] > 0


def test_a_replayed_return_tracks_the_real_one_where_the_model_knows_the_dynamics(world):
    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import load_world_model
    from ldt.evaluation.world_report import replayed_returns

    data_dir, out = world
    wm, _ = load_world_model(str(out))
    data = Transitions.from_episodes(LatentEpisodes.load(str(data_dir)))
    got = replayed_returns(wm, data, np.unique(data.episode).tolist(), horizons=(3, 15, 500))
    assert set(got) == {3, 15} and got[3]["episodes"] >= got[15]["episodes"] >= 5, got  # none lasts 500 steps
    # reward = z0 + z1 under known linear dynamics: over 3 steps the noise has barely accumulated
    assert got[3]["correlation"] > 0.9 and abs(got[3]["predicted"] - got[3]["real"]) < 0.2 * np.abs(got[3]["real"]) + 0.3
    assert got[15]["correlation"] > 0.8 and got[15]["predicted"] == pytest.approx(got[15]["real"], rel=0.15), got


def test_the_uncertainty_is_the_members_std_in_units_of_the_latents_spread(world):
    from ldt.evaluation.dream import load_world_model

    wm, _ = load_world_model(str(world[1]))
    g = torch.Generator().manual_seed(0)
    z, a = torch.randn(7, wm.config.history, D, generator=g), torch.rand(7, wm.config.history, 3, generator=g)
    r, mask = torch.randn(7, wm.config.history, generator=g), torch.ones(7, wm.config.history)
    got = wm.step(z, a, r, mask)["uncertainty"]
    members = wm.members(z, a, r, mask)["z"]                                        # (5, 7, D)
    want = (members.std(dim=0, unbiased=True) / wm.z_std).mean(-1)
    assert got.shape == (7,) and torch.allclose(got, want, rtol=1e-5, atol=1e-7) and (got > 0).all()


def test_a_dream_without_its_uncertainty_stop_stays_in_the_datas_box(world):
    from ldt.data.contracts import read_columns
    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import DreamBatch, load_world_model

    data_dir, out = world
    wm, _ = load_world_model(str(out))
    c = wm.config
    cols = read_columns(data_dir, ["next.reward", "observation.latent"])
    assert cols["next.reward"].min() <= c.reward_min < c.reward_max <= cols["next.reward"].max()
    assert 1.0 < c.latent_clip < 20.0
    data = Transitions.from_episodes(LatentEpisodes.load(str(data_dir)))
    lo, hi = wm.z_mean - c.latent_clip * wm.z_std, wm.z_mean + c.latent_clip * wm.z_std
    r_lo, r_hi = c.reward_min, c.reward_max

    def outside() -> tuple[int, int]:
        """Steps with a latent, and rewards, outside the box, over dreams driven by actions far beyond the data's."""
        dreams = DreamBatch(wm, data, c.holdout_episodes, prefix=5, max_steps=400, stop_uncertainty=float("inf"))
        rng, n_z, n_r = np.random.default_rng(0), 0, 0
        while not dreams.done.all():
            live = ~dreams.done
            res = dreams.step(rng.uniform(-30, 30, (len(live), 3)).astype(np.float32))
            n_z += int(((dreams.z[live, -1] < lo - 1e-5) | (dreams.z[live, -1] > hi + 1e-5)).any(1).sum())
            n_r += int(((res["reward"][live] < r_lo - 1e-5) | (res["reward"][live] > r_hi + 1e-5)).sum())
        return n_z, n_r

    assert outside() == (0, 0)
    box = (c.latent_clip, c.reward_min)
    c.latent_clip, c.reward_min = None, None  # a checkpoint from before the box: its dreams leave it
    try:
        n_z, n_r = outside()
    finally:
        c.latent_clip, c.reward_min = box
    assert n_z > 0 and n_r > 0


def test_a_dreams_expected_return_counts_the_terminations_the_model_expects(world):
    """The linear world's episodes (random actions) terminate 74% of the time; the model gives a termination a
    probability well below one half even where it happens, so the p > 0.5 call alone ends few dreams. The dream's
    survival (the product of 1 - p) expects about as many terminations as the real episodes had, and its expected
    return is the sum of the rewards each weighted by the survival before it (the plain return: unweighted)."""
    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import DreamBatch, load_world_model

    data_dir, out = world
    wm, _ = load_world_model(str(out))
    episodes = LatentEpisodes.load(str(data_dir))
    data = Transitions.from_episodes(episodes)
    firsts = {int(e): int(data.rows_of([int(e)])[0]) for e in np.unique(data.episode)}
    eps = [e for e, f in firsts.items() if data.end[f] - f > 6]
    real = float(np.mean([data.term.numpy()[data.end[firsts[e]] - 1] for e in eps]))
    rng = np.random.default_rng(0)
    called, expected = [], []
    for _ in range(3):
        dreams = DreamBatch(wm, data, eps, prefix=5, max_steps=60, stop_uncertainty=float("inf"))
        plain, weighted, survival = dreams.returns.copy(), dreams.returns.copy(), np.ones(len(eps))
        while not dreams.done.all():
            live = ~dreams.done
            a = np.stack([rng.uniform(-1, 1, len(eps)), rng.uniform(0, 1, len(eps)),
                          0.3 * rng.uniform(0, 1, len(eps))], 1).astype(np.float32)
            res = dreams.step(a)
            plain[live] += res["reward"][live]
            weighted[live] += survival[live] * res["reward"][live]  # the rule, by hand
            survival[live] *= 1 - res["p_terminated"][live]
            survival[res["terminated"]] = 0.0
        np.testing.assert_allclose(dreams.returns, plain, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(dreams.expected, weighted, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(dreams.survival, survival, rtol=1e-6, atol=1e-9)
        called.append(np.mean(dreams.ended_by == "termination"))
        expected.append(1 - dreams.survival.mean())
    assert real > 0.6
    assert abs(np.mean(expected) - real) < 0.15 and np.mean(called) < real - 0.3, (real, called, expected)


def test_the_dream_is_a_gymnasium_env(world):
    from gymnasium.utils.env_checker import check_env

    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import DreamEnv, load_world_model

    data_dir, out = world
    wm, _ = load_world_model(str(out))
    data = Transitions.from_episodes(LatentEpisodes.load(str(data_dir)))
    env = DreamEnv(wm, data, wm.config.holdout_episodes, prefix=5, max_steps=40)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (D,) and info["episode"] in wm.config.holdout_episodes
    first = data.rows_of([info["episode"]])[0]
    np.testing.assert_allclose(obs, data.z[first + 5].numpy())  # the dream takes over after the real prefix
    steps, done = 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps, done = steps + 1, terminated or truncated
    assert 1 <= steps <= 35 and np.isfinite(reward) and info["uncertainty"] >= 0


def test_a_dreaming_policy_starts_from_the_real_prefix_and_ended_dreams_cost_nothing(world, tmp_path):
    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes
    from ldt.evaluation.dream import DreamBatch, dreaming_policy, load_world_model

    data_dir, out = world
    dt = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(data_dir), "--out", str(dt), "--preset", "tiny", "--steps", "4"]) == 0
    wm, _ = load_world_model(str(out))
    data = Transitions.from_episodes(LatentEpisodes.load(str(data_dir)))
    eps = [int(e) for e in wm.config.holdout_episodes[:3]]
    prefix = np.array([3, 12, 30])  # shorter than the DT's 8-step context, and longer
    dreams = DreamBatch(wm, data, eps, prefix=prefix, max_steps=prefix + np.array([1, 5, 9]))
    policy = dreaming_policy(str(dt), wm, target_return=50.0)
    dreams.prime(policy)
    k = policy.context
    for b, (e, p) in enumerate(zip(eps, prefix)):
        first = int(data.rows_of([e])[0])
        seen = min(k, p)
        assert policy.mask[b].sum() == seen and policy.steps[b] == p  # the next step is the real step p
        np.testing.assert_array_equal(policy.timesteps[b, -seen:], np.arange(p - seen, p))
        np.testing.assert_allclose(policy.states[b, -seen:], data.z[first + p - seen:first + p].numpy())
        np.testing.assert_allclose(policy.actions[b, -seen:], data.a[first + p - seen:first + p].numpy())
        earned = np.cumsum(np.concatenate([[0.0], data.r[first:first + p].numpy()]))  # before each step
        np.testing.assert_allclose(policy.rtg[b, -seen:, 0], 50.0 - earned[p - seen:p], rtol=1e-5, atol=1e-4)
        assert policy.returns_to_go[b] == pytest.approx(50.0 - earned[p], abs=1e-4)
    alone = DreamBatch(wm, data, eps[2:], prefix=prefix[2:], max_steps=prefix[2:] + 9)
    while not dreams.done.all():
        live, ended = np.flatnonzero(~dreams.done), np.flatnonzero(dreams.done)
        before, frozen = policy.steps.copy(), dreams.z[ended].clone()
        actions = dreams.act(policy)
        assert (policy.steps[live] == before[live] + 1).all()
        assert (policy.steps[ended] == before[ended]).all()  # an ended dream is not acted for
        res = dreams.step(actions)
        assert torch.equal(dreams.z[ended], frozen) and (res["reward"][ended] == 0).all()  # nor stepped
        if 2 in live:  # the third dream, stepped beside the others, is the same dream stepped alone
            alone.step(actions[2:])
            np.testing.assert_allclose(dreams.z[2].numpy(), alone.z[0].numpy(), rtol=1e-5, atol=1e-6)
        policy.observe_batch(live, res["reward"][live])
    assert dreams.steps[0] == prefix[0] + 1 and (dreams.steps <= prefix + np.array([1, 5, 9])).all()


def test_a_world_model_dreams_without_its_dataset_from_the_starts_it_keeps(world, tmp_path):
    import shutil

    from ldt.evaluation.dream import _dream_data, dream_evaluate
    from ldt.evaluation.dream_starts import STARTS_FILE, load_starts

    data_dir, out = world
    dt = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(data_dir), "--out", str(dt), "--preset", "tiny", "--steps", "4"]) == 0
    starts = load_starts(out)
    hold = json.loads((out / "config.json").read_text())["holdout_episodes"]
    assert set(np.unique(starts.episode)) <= set(hold) and len(starts.z) == 21 * len(np.unique(starts.episode))
    assert (out / STARTS_FILE).stat().st_size < 100_000
    kept = dream_evaluate(str(dt), str(out), episodes=5, max_steps=45, seed=4)
    # the same dreams read from the dataset: the stored rows are those rows
    moved = tmp_path / "wm-no-starts"
    shutil.copytree(out, moved)
    (moved / STARTS_FILE).unlink()
    _dream_data.cache_clear()
    from_data = dream_evaluate(str(dt), str(moved), episodes=5, max_steps=45, seed=4)
    assert kept["dream_episodes"] == from_data["dream_episodes"]
    np.testing.assert_allclose(kept["returns"], from_data["returns"], rtol=1e-5, atol=1e-5)
    # and with the dataset gone, the checkpoint alone still dreams
    alone = tmp_path / "wm-alone"
    shutil.copytree(out, alone)
    cfg = json.loads((alone / "config.json").read_text())
    cfg["dataset"]["repo_id"] = str(tmp_path / "nowhere")
    (alone / "config.json").write_text(json.dumps(cfg))
    np.testing.assert_allclose(dream_evaluate(str(dt), str(alone), episodes=5, max_steps=45, seed=4)["returns"],
                               kept["returns"], rtol=1e-5, atol=1e-5)
    (alone / STARTS_FILE).write_bytes(b"not safetensors")
    with pytest.raises(Exception, match="corrupt dream starts"):
        dream_evaluate(str(dt), str(alone), episodes=2, max_steps=30)


def test_a_latent_policy_is_evaluated_in_the_dream(world, tmp_path, capsys):
    data_dir, out = world
    dt = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(data_dir), "--out", str(dt), "--preset", "tiny", "--steps", "4"]) == 0
    res = tmp_path / "dream.json"
    assert main(["eval", "--policy", str(dt), "--world-model", str(out), "--episodes", "6", "--max-steps", "60",
                 "--out", str(res)]) == 0
    said = capsys.readouterr().out
    assert "in the dream of" in said and "over 6 dreams" in said
    got = json.loads(res.read_text())
    assert got["dream"] and len(got["returns"]) == 6 and all(np.isfinite(got["returns"]))
    assert all(21 <= n <= 60 for n in got["lengths"]) and set(got["ended_by"]) <= {"termination", "uncertainty",
                                                                                     "max_steps"}


def test_snapshots_are_chosen_in_the_dream_and_the_choice_plays_no_env_seed(world, tmp_path, capsys):
    from ldt.env.factory import DEFAULT_VAL_SEED
    from ldt.evaluation.dream import dream_evaluate

    data_dir, out = world
    run = tmp_path / "bc"
    assert main(["train", "bc", "--dataset", str(data_dir), "--out", str(run), "--preset", "tiny", "--steps", "8",
                 "--snapshots", "3"]) == 0
    assert main(["select-checkpoint", "--policy", str(run), "--world-model", str(out), "--episodes", "4",
                 "--max-steps", "40"]) == 0
    assert "dream means in" in capsys.readouterr().out
    curve = json.loads((run / "validation.json").read_text())
    assert curve["steps"] == [2, 4, 8] and curve["settings"]["world_model"] == str(out)
    for step, mean in zip(curve["steps"], curve["means"]):  # each score is that snapshot's own dream
        again = dream_evaluate(str(run / "snapshots" / f"step-{step:07d}"), str(out), episodes=4, max_steps=40,
                               seed=DEFAULT_VAL_SEED)
        assert again["mean"] == pytest.approx(mean)
    assert curve["chosen_step"] == curve["steps"][int(np.argmax(curve["means"]))]
    selected = json.loads((run / "selected" / "config.json").read_text())
    assert selected["checkpoint_search"]["settings"]["world_model"] == str(out) and selected["val_seeds"] == []


def test_the_card_decodes_imagined_latents_with_the_datasets_vae_and_gives_psnr_per_horizon(tiny_chain, tmp_path):
    out = tmp_path / "wm"
    assert main(["train-world-model", "--dataset", str(tiny_chain.latent), "--out", str(out), "--preset", "tiny",
                 "--steps", "30", "--threads", "1"]) == 0
    decoded = json.loads((out / "metrics.json").read_text())["decoded"]
    assert "skipped" not in decoded, decoded
    psnr = {int(h): v for h, v in decoded["psnr"].items()}
    assert set(psnr) <= {1, 5, 15, 50} and 1 in psnr and all(5.0 < v <= 100.0 for v in psnr.values()), psnr
    assert (out / "imagined_frames.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    card = (out / "README.md").read_text()
    assert "| PSNR (dB) |" in card and f"{psnr[1]:.1f}" in card and "imagined_frames.png" in card
    from ldt.evaluation.world_frames import _psnr

    frames = np.random.default_rng(0).integers(0, 256, (2, 8, 8, 3), dtype=np.uint8)
    assert _psnr(frames, frames) == 100.0 and _psnr(frames, 255 - frames) < 10.0


def test_resume_continues_and_other_data_is_refused(tmp_path, capsys):
    data = linear_world(tmp_path / "lat", episodes=6, length=30)
    out = tmp_path / "wm"
    argv = ["train-world-model", "--dataset", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1"]
    assert main([*argv, "--steps", "30"]) == 0
    first = json.loads((out / "metrics.json").read_text())
    assert main([*argv, "--steps", "60", "--resume"]) == 0
    assert json.loads((out / "metrics.json").read_text())["steps"] == 60 and first["steps"] == 30
    other = linear_world(tmp_path / "other", episodes=6, length=30, seed=1)
    capsys.readouterr()
    assert main(["train-world-model", "--dataset", str(other), "--out", str(out), "--preset", "tiny", "--steps", "90",
                 "--resume"]) == 2
    assert "dataset" in capsys.readouterr().err
    assert main([*argv, "--steps", "90"]) == 2  # without --resume: the folder is a run already


def test_a_registered_world_model_type_trains_and_dreams_through_the_verbs(world, tmp_path, capsys):
    """A new dynamics model is one module plus `register_world_model`: here a variant that also reads 2 more steps
    of history by default; train-world-model --model trains it, and eval --world-model loads that class back."""
    from dataclasses import dataclass

    from ldt.evaluation.dream import load_world_model
    from ldt.models.registry import register_world_model, unregister_world_model, world_model_types
    from ldt.models.world import PRESETS, WorldModel, WorldModelConfig

    @dataclass
    class LongConfig(WorldModelConfig):
        model_type: str = "world-model-long"
        history: int = 6

    class LongWorldModel(WorldModel):
        config_class = LongConfig

    data_dir, _ = world
    register_world_model("world-model-long", lambda: (LongWorldModel, LongConfig, {"tiny": dict(PRESETS["tiny"])}))
    try:
        assert "world-model-long" in world_model_types()
        out = tmp_path / "wm-long"
        assert main(["train-world-model", "--model", "world-model-long", "--dataset", str(data_dir), "--out", str(out),
                     "--preset", "tiny", "--steps", "30", "--threads", "1"]) == 0
        cfg = json.loads((out / "config.json").read_text())
        assert cfg["model_type"] == "world-model-long" and cfg["history"] == 6 and cfg["steps"] == 30
        wm, _ = load_world_model(str(out))
        assert type(wm) is LongWorldModel and wm.config.history == 6
        assert main(["train-world-model", "--model", "world-model-nope", "--dataset", str(data_dir), "--out",
                     str(tmp_path / "never")]) == 2  # argparse: an unregistered type, before any work
        assert not (tmp_path / "never").exists() and "invalid choice: 'world-model-nope'" in capsys.readouterr().err
    finally:
        unregister_world_model("world-model-long")
    from ldt.core.errors import ContractError

    with pytest.raises(ContractError, match="model_type 'world-model-long', not one of world-model"):
        load_world_model(str(out))  # unregistered again: named, not a KeyError


@pytest.mark.slow
def test_kill_9_mid_run_then_resume_gives_the_uninterrupted_weights(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from safetensors.torch import load_file

    data = linear_world(tmp_path / "lat", episodes=8, length=30)
    flags = ["--dataset", str(data), "--preset", "tiny", "--steps", "600", "--hidden-size", "32", "--batch-size",
             "32", "--horizon", "3", "--threads", "1"]
    assert main(["train-world-model", *flags, "--out", str(tmp_path / "straight")]) == 0
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "ldt", "train-world-model", *flags, "--out", str(killed)],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "HF_HUB_OFFLINE": "1"})
    state = killed / "training_state" / "world_state.pt"
    deadline = time.time() + 300
    while time.time() < deadline and not state.is_file() and proc.poll() is None:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the process and anything it started, mid-run
    assert proc.wait() == -signal.SIGKILL and state.is_file() and not (killed / "model.safetensors").is_file()
    step = torch.load(state, weights_only=False)["step"]
    assert 0 < step < 600
    assert main(["train-world-model", *flags, "--out", str(killed), "--resume"]) == 0
    a, b = load_file(tmp_path / "straight" / "model.safetensors"), load_file(killed / "model.safetensors")
    assert a.keys() == b.keys()
    for k in a:  # the saved optimizer, window sampler and torch RNG states: the same run, bit for bit
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    assert json.loads((killed / "metrics.json").read_text())["steps"] == 600
