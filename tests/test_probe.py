"""Issue 15: `ldt probe`, ridge probes from latents to driving quantities, scored on holdout episodes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from raw_data import write_raw_dataset

from ldt.cli.main import main
from ldt.evaluation.probe import QUANTITIES, TELEMETRY_QUANTITIES, fit_probes, replay_quantities, track_pose


def _synthetic(n_eps=10, length=300, dim=32, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n_eps * length, dim)) * rng.uniform(0.2, 3.0, size=dim) + rng.normal(size=dim)
    episodes = np.repeat(np.arange(n_eps), length)
    return rng, z, episodes


def test_probe_recovers_a_linear_quantity_and_not_a_random_one():
    rng, z, episodes = _synthetic()
    w = rng.normal(size=z.shape[1])
    targets = {"linear": z @ w + 3.0 + 0.01 * rng.normal(size=len(z)), "random": rng.normal(size=len(z))}
    out = fit_probes(z, targets, episodes, holdout=[2, 7])
    assert out["linear"]["r2_holdout"] > 0.999
    assert np.allclose(out["linear"]["coef"], w, atol=0.01) and out["linear"]["intercept"] == pytest.approx(3, abs=0.05)
    assert abs(out["random"]["r2_holdout"]) < 0.02  # nothing to find: R² ~ 0 on unseen episodes
    assert out["random"]["relative_alpha"] >= out["linear"]["relative_alpha"]  # CV shrinks the random one harder


def test_probe_is_scored_on_unseen_episodes_only():
    """A quantity that is a different constant per episode is perfectly 'explained' in training by an
    episode-identifying latent, but a probe cannot carry it to episodes it has not seen."""
    rng, z, episodes = _synthetic(n_eps=12, dim=8)
    z[:, 0] = episodes  # the latent knows the episode
    y = rng.normal(size=12)[episodes] + 0.01 * rng.normal(size=len(z))
    out = fit_probes(z, {"per_episode": y}, episodes, holdout=[0, 5, 11])
    assert out["per_episode"]["r2_holdout"] < 0.5


def test_track_pose_is_zero_at_the_start_and_follows_the_car():
    from ldt.env.factory import make_env

    env = make_env()
    env.reset(seed=3)
    lateral, heading = track_pose(env)
    assert abs(lateral) < 0.5 and abs(heading) < 0.05  # the car starts on the centre line, facing along it
    hull = env.unwrapped.car.hull
    left = hull.GetWorldVector((-1.0, 0.0))  # the hull's -x axis points to the driver's left
    hull.position = (hull.position[0] + 3 * left[0], hull.position[1] + 3 * left[1])
    hull.angle = hull.angle + 0.3  # counter-clockwise: towards the left
    lateral, heading = track_pose(env)
    assert lateral == pytest.approx(3.0, abs=0.3) and heading == pytest.approx(0.3, abs=0.05)
    env.close()


def test_replay_detects_actions_that_do_not_reproduce_the_rewards(tmp_path):
    from ldt.core.errors import ContractError

    seeds, actions = np.array([4] * 20), np.tile(np.array([[0.0, 0.5, 0.0]], np.float32), (20, 1))
    with pytest.raises(ContractError, match="seed 4 diverged at frame 0"):
        replay_quantities(seeds, actions, np.full(20, 123.0, np.float32), np.array([0]), np.array([20]),
                          progress=False)


@pytest.fixture(scope="module")
def latent(tmp_path_factory):
    """A tiny trained VAE (train-vae, tiny preset) and the latent dataset it encodes."""
    root = tmp_path_factory.mktemp("probe")
    raw = write_raw_dataset(root / "raw", episodes=4, steps=40, seed=11)
    assert main(["train-vae", "--dataset", str(raw), "--out", str(root / "vae"), "--preset", "tiny",
                 "--steps", "10", "--threads", "1"]) == 0
    assert main(["encode", "--dataset", str(raw), "--vae", str(root / "vae"), "--out", str(root / "lat")]) == 0
    return root


@pytest.mark.slow
def test_probe_runs_end_to_end_and_writes_the_card(latent, capsys):
    out = latent / "probe"
    assert main(["probe", "--dataset", str(latent / "lat"), "--out", str(out), "--vae", str(latent / "vae"),
                 "--write-card", "--holdout-fraction", "0.25"]) == 0
    printed = capsys.readouterr().out
    res = json.loads((out / "probes.json").read_text())
    assert set(res["probes"]) == set(QUANTITIES) and res["frames"] == 160 and len(res["holdout_episodes"]) == 1
    for q, p in res["probes"].items():
        assert math.isfinite(p["r2_holdout"]) and len(p["coef"]) == 256, q
        assert p["source"] == ("observation.state" if q in TELEMETRY_QUANTITIES else "replay"), q
        assert f"| {q} | {p['r2_holdout']:.3f} |" in printed
    # replaying seeds + actions reproduces the recorded telemetry exactly: the pose from replay is the real one
    assert res["replay_vs_state_max_abs"] == {q: 0.0 for q in TELEMETRY_QUANTITIES}
    # a gas-only start from rest: speed rises from 0 over each episode, so its spread is real
    assert res["probes"]["speed"]["target_std"] > 1.0
    # 40-step episodes end inside the opening zoom (the first 50 frames): no frame counts as "on road"
    assert res["on_road_frames"] == 0 and res["probes"]["lateral_offset"]["r2_holdout_on_road"] is None
    assert (out / "fig_speed_traversal.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    card = (latent / "vae" / "README.md").read_text()
    assert "## Latent probes" in card and "| speed |" in card and "PSNR" in card
    assert json.loads((latent / "vae" / "probes.json").read_text())["holdout_episodes"] == res["holdout_episodes"]


def test_probe_refuses_a_raw_dataset(latent, capsys):
    assert main(["probe", "--dataset", str(latent / "raw")]) == 2
    assert "observation.latent" in capsys.readouterr().err
