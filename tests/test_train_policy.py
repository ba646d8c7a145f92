"""`ldt train-policy`: Table 1 settings read back from SB3, tiny train/save/resume, SB3Policy driving the env."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch.nn as nn

from ldt.cli.main import main
from ldt.env.factory import make_env
from ldt.policies import PolicySpecError, make_policy
from ldt.models.ppo.config import PRESETS, TrainPolicyConfig
from ldt.training.ppo import build_model, latest_checkpoint
from ldt.models.ppo.envs import make_training_env
from ldt.models.ppo.card import read_episodes

# a run that finishes in seconds: 2 envs x 16 steps per update, 20-frame training episodes
TINY = ["--n-envs", "2", "--n-steps", "16", "--batch-size", "16", "--save-every", "32",
        "--episode-steps", "20", "--eval-episodes", "2", "--eval-max-steps", "15"]


def _train(algo: str, out: Path, *extra: str) -> None:
    assert main(["train-policy", algo, "--out", str(out), *extra]) == 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """One tiny run per algorithm, 64 timesteps each (then resumed to 96 by test_resume)."""
    root = tmp_path_factory.mktemp("train_policy")
    out = {}
    for algo in ("ppo", "ppo-lstm"):
        out[algo] = root / algo
        _train(algo, out[algo], "--timesteps", "64", *TINY)
    return out


@pytest.mark.parametrize("algo", ["ppo", "ppo-lstm"])
def test_paper_preset_is_table_1(algo):
    cfg = PRESETS["paper"]
    env = make_training_env(cfg)
    model = build_model(algo, "paper", env)
    try:
        assert (model.n_envs, model.n_steps, model.batch_size, model.n_epochs) == (8, 512, 128, 10)
        assert (model.gamma, model.gae_lambda, model.ent_coef, model.vf_coef) == (0.99, 0.95, 0.0, 0.5)
        assert model.max_grad_norm == 0.5
        assert model.clip_range(1.0) == 0.2 and model.clip_range(0.0) == 0.2
        assert model.learning_rate == 1e-4 and model.lr_schedule(1.0) == 1e-4 and model.lr_schedule(0.0) == 1e-4
        assert model.use_sde is True and model.sde_sample_freq == 4
        assert model.get_vec_normalize_env() is None  # norm_obs False, norm_reward False
        policy = model.policy
        assert policy.activation_fn is nn.GELU and policy.ortho_init is False
        assert policy.use_sde and np.allclose(policy.log_std.detach().numpy(), -2.0)
        # 2 stacked 64x64 grayscale frames, channel-first after SB3's VecTransposeImage
        assert model.observation_space.shape == (2, 64, 64)
        assert model.observation_space.dtype == np.uint8
        assert env.stacked_obs.n_stack == 2 and env.observation_space.shape == (64, 64, 2)
        assert PRESETS["paper"].timesteps == 4_000_000
        if algo == "ppo-lstm":
            assert type(model).__name__ == "RecurrentPPO"
            assert type(policy).__name__ == "RecurrentActorCriticCnnPolicy"
            assert policy.lstm_actor.hidden_size == 128 and policy.lstm_output_dim == 128
            assert policy.lstm_critic is None and not policy.shared_lstm  # enable_critic_lstm=False
            assert isinstance(policy.critic, nn.Linear)
        else:
            assert type(model).__name__ == "PPO" and type(policy).__name__ == "ActorCriticCnnPolicy"
    finally:
        env.close()


def test_quick_preset_normalises_rewards_only():
    env = make_training_env(PRESETS["cpu"])
    model = build_model("ppo", "cpu", env)
    vec = model.get_vec_normalize_env()
    assert vec is not None and vec.norm_reward and not vec.norm_obs
    assert model.n_envs == 4 and model.n_steps == 128 and model.learning_rate == 3e-4
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "ppo-lstm"])
def test_tiny_run_writes_a_model_repo(runs, algo):
    out = runs[algo]
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == algo and config["status"] == "done" and config["num_timesteps"] == 64
    assert config["transform"] == {"name": "resize_gray", "size": 64, "grayscale": True}
    assert config["frame_stack"] == 2 and config["env_id"] == "ldt/CarRacing-v3"
    assert config["hyperparameters"]["n_steps"] == 16
    ev = config["eval"]
    assert ev["episodes"] == 2 and len(ev["returns"]) == 2
    assert ev["mean"] == pytest.approx(np.mean(ev["returns"]), abs=0.01)
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlibrary_name:") and f"{ev['mean']:.2f}" in card
    assert (out / "model.zip").stat().st_size > 100_000
    assert (out / "vecnormalize.pkl").exists()  # quick preset normalises rewards
    assert latest_checkpoint(out)[0] == 64
    assert (out / "checkpoints" / "model_32_steps.zip").exists()
    assert any((out / "tensorboard").rglob("events.out.tfevents*"))
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"
    eps = read_episodes(out)
    # 20-frame episodes at action repeat 2 = 10 decisions per env: 2 envs x 64/2 steps -> 6 episodes
    assert len(eps) == 6 and set(eps[:, 3]) == {20}
    assert len(list((out / "monitor").glob("*.monitor.csv"))) == 2


def test_resume_continues_the_timestep_counter(runs):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    out = runs["ppo"]
    before = PPO.load(out / "model.zip")
    count_before = VecNormalize.load(str(out / "vecnormalize.pkl"), make_training_env(TrainPolicyConfig(n_envs=1))).ret_rms.count
    assert main(["train-policy", "ppo", "--out", str(out), "--resume", "--timesteps", "96"]) == 0
    after = PPO.load(out / "model.zip")
    assert before.num_timesteps == 64 and after.num_timesteps == 96
    assert latest_checkpoint(out)[0] == 96
    # the 32 new timesteps were trained: weights moved, the optimiser's step count went on from 64's
    w0 = before.policy.state_dict()["action_net.weight"]
    assert not np.allclose(w0.numpy(), after.policy.state_dict()["action_net.weight"].numpy())
    def adam_steps(m):
        return int(next(iter(m.policy.optimizer.state_dict()["state"].values()))["step"].item())

    # quick preset, 2 envs x 16 steps = 32 samples/update, 2 minibatches x 4 epochs = 8 Adam steps an
    # update: 64 timesteps -> 16 steps; one more update on resume -> 24 (a fresh optimiser would say 8)
    assert adam_steps(before) == 16 and adam_steps(after) == 24
    count_after = VecNormalize.load(str(out / "vecnormalize.pkl"),
                                    make_training_env(TrainPolicyConfig(n_envs=1))).ret_rms.count
    assert count_after > count_before  # reward statistics carried on, not restarted
    eps = read_episodes(out)
    assert eps[:, 0].max() > 64 and np.all(np.diff(eps[:, 0]) >= 0)
    assert json.loads((out / "config.json").read_text())["num_timesteps"] == 96


@pytest.mark.parametrize("algo", ["ppo", "ppo-lstm"])
def test_sb3_policy_drives_the_raw_env(runs, algo):
    policy = make_policy(f"{algo}:{runs[algo]}")
    info = policy.describe()
    assert info["algo"] == algo and info["stochastic"] and len(info["checkpoint"]["hash"]) == 64
    env = make_env(max_episode_steps=30)

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        policy.reset(env, seed)
        actions, done = [], False
        while not done:
            a = policy.act(obs, env)
            assert a.dtype == np.float32 and a.shape == (3,)
            assert -1 <= a[0] <= 1 and 0 <= a[1] <= 1 and 0 <= a[2] <= 1
            obs, r, term, trunc, _ = env.step(a)
            policy.observe(float(r))
            actions.append(a)
            done = term or trunc
        return np.array(actions), policy

    a1, _ = episode(3)
    state_after_1 = None if policy.state is None else policy.state[0].copy()
    a2, _ = episode(3)
    a3, _ = episode(4)
    assert len(a1) == 30
    # the quick preset repeats each action for 2 frames
    assert np.array_equal(a1[0::2], a1[1::2])
    np.testing.assert_array_equal(a1, a2)  # same seed, same stochastic actions: state was reset
    assert not np.allclose(a1, a3)  # sampled, not deterministic
    if algo == "ppo-lstm":
        assert state_after_1.shape == (1, 1, 128) and np.abs(state_after_1).sum() > 0
        policy.reset(env, 0)
        assert policy.state is None


def test_missing_and_corrupt_checkpoints_name_the_file(runs, tmp_path, capsys):
    with pytest.raises(PolicySpecError, match="/nonexistent"):
        make_policy("ppo:/nonexistent")
    bad = tmp_path / "bad"
    shutil.copytree(runs["ppo"], bad)
    data = (bad / "model.zip").read_bytes()
    (bad / "model.zip").write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(PolicySpecError, match=f"{bad / 'model.zip'}.*corrupt"):
        make_policy(f"ppo:{bad}")
    (bad / "model.zip").unlink()
    with pytest.raises(PolicySpecError, match=f"{bad / 'model.zip'}.*missing"):
        make_policy(f"ppo:{bad}")
    with pytest.raises(PolicySpecError, match="holds a 'ppo-lstm' policy"):
        make_policy(f"ppo:{runs['ppo-lstm']}")
    (bad / "config.json").unlink()
    with pytest.raises(PolicySpecError, match=f"{bad / 'config.json'}"):
        make_policy(f"ppo:{bad}")
    # the CLI: a one-line error and exit status 2
    assert main(["train-policy", "ppo", "--out", str(tmp_path / "empty"), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "empty" in err
    assert main(["train-policy", "ppo", "--out", str(runs["ppo"]), "--timesteps", "32"]) == 2
    assert "--resume" in capsys.readouterr().err
    # a truncated checkpoint on --resume names that file
    shutil.rmtree(bad)
    shutil.copytree(runs["ppo-lstm"], bad)
    steps, zip_path = latest_checkpoint(bad)
    zip_path.write_bytes(zip_path.read_bytes()[:1000])
    assert main(["train-policy", "ppo-lstm", "--out", str(bad), "--resume", "--timesteps", "96"]) == 2
    err = capsys.readouterr().err.strip()
    assert str(zip_path) in err and err.count("\n") == 0


@pytest.mark.slow
def test_policies_plug_into_collect_and_eval(runs, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.data.contracts import read_ldt_meta

    data = tmp_path / "raw"
    assert main(["collect", "--behaviour", f"ppo:{runs['ppo']}", "--behaviour", f"ppo-lstm:{runs['ppo-lstm']}",
                 "--episodes", "2", "--max-steps", "30", "--out", str(data)]) == 0
    meta = read_ldt_meta(data)
    assert [p["spec"].split(":")[0] for p in meta["policies"]] == ["ppo", "ppo-lstm"]
    assert all(len(p["checkpoint"]["hash"]) == 64 for p in meta["policies"])
    ds = LeRobotDataset("local/raw", root=data)
    assert ds.num_episodes == 2 and ds.num_frames == 60
    assert {int(np.asarray(x).ravel()[0]) for x in ds.hf_dataset["policy_index"]} == {0, 1}
    for algo in ("ppo", "ppo-lstm"):
        res_path = tmp_path / f"{algo}.json"
        assert main(["eval", "--policy", f"{algo}:{runs[algo]}", "--episodes", "2", "--max-steps", "30",
                     "--out", str(res_path)]) == 0
        res = json.loads(res_path.read_text())
        assert res["episodes"] == 2 and len(res["returns"]) == 2
        assert res["mean"] == pytest.approx(np.mean(res["returns"]), abs=1e-6)
