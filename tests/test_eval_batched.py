"""Batched `ldt eval`: envs in lockstep give the sequential path's returns (and actions), seed for seed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from latent_data import write_latent_dataset

from ldt.cli.main import main
from ldt.core.errors import UsageError
from ldt.env.factory import draw_seeds
from ldt.env.factory import make_env
from ldt.evaluation.loop import EvalConfig, evaluate
from ldt.env.lockstep import run_lockstep
from ldt.policies import make_policy
from ldt.core.precision import resolve_precision

STEPS = 40  # per episode: long enough for the car to move off the start and the DT's actions to vary


def make_tiny_dt(base: Path) -> tuple[Path, Path, Path]:
    """(DT checkpoint, its VAE, another VAE): an untrained tiny VAE, a latent dataset pinned to it, a DT on it."""
    from ldt.data.contracts import folder_hash
    from ldt.training.offline import train
    from ldt.models.vae import VAEGAN, preset_config

    torch.manual_seed(0)
    VAEGAN(preset_config("tiny")).save_pretrained(base / "vae")
    torch.manual_seed(1)
    VAEGAN(preset_config("tiny")).save_pretrained(base / "other_vae")
    vae = VAEGAN(preset_config("tiny"))
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    lat = write_latent_dataset(base / "lat", [40, 30], dim=vae.latent_dim, encoder=encoder)
    dt = train("dt", str(lat), base / "dt", preset="tiny", overrides={"steps": 5, "context": 4}, progress=False)
    return Path(dt), base / "vae", base / "other_vae"


@pytest.fixture(scope="module")
def tiny_dt(tmp_path_factory):
    return make_tiny_dt(tmp_path_factory.mktemp("eval_batched"))


def _rollouts(policy, jobs, n_envs, stock=False):
    envs = [make_env("stock" if stock else "exact", max_episode_steps=STEPS) for _ in range(n_envs)]
    try:
        return run_lockstep(envs, policy, jobs, record_actions=True)
    finally:
        for env in envs:
            env.close()


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["auto", "fp32"])
def test_batched_dt_matches_sequential_seed_for_seed(tiny_dt, precision):
    dt, _, _ = tiny_dt
    policy = make_policy(str(dt), precision=precision)
    jobs = [(s, None) for s in draw_seeds(11, 5)]
    seq = _rollouts(policy, jobs, n_envs=1)
    # 3 envs for 5 episodes: slots are reused, and the last episodes run with a batch of 2
    bat = _rollouts(policy, jobs, n_envs=3)
    assert [r["seed"] for r in bat] == [s for s, _ in jobs]  # results come back in seed order
    assert [r["return"] for r in bat] == [r["return"] for r in seq]
    assert [r["length"] for r in bat] == [r["length"] for r in seq] == [STEPS] * 5
    steer = np.concatenate([r["actions"][:, 0] for r in seq])
    assert steer.std() > 1e-3  # the actions react to the frames: the comparison can fail
    for a, b in zip(seq, bat):
        if resolve_precision(precision, "cpu") == "bf16":
            # oneDNN's bf16 kernels: every row identical whatever the batch (measured; see LatentPolicy)
            np.testing.assert_array_equal(a["actions"], b["actions"])
        else:
            # float32 GEMM kernels are chosen by matrix size: rows may differ in the last bit
            np.testing.assert_allclose(a["actions"], b["actions"], rtol=0, atol=1e-5)


def test_batched_contexts_do_not_leak_between_episodes(tiny_dt):
    """Each slot's context, step counter and return-to-go are its own: a slot reused by the next seed starts clean."""
    dt, _, _ = tiny_dt
    policy = make_policy(str(dt), precision="bf16", target_return=50.0)
    jobs = [(s, None) for s in draw_seeds(3, 3)]
    envs = [make_env(max_episode_steps=STEPS) for _ in range(2)]
    res = run_lockstep(envs, policy, jobs, record_actions=True)
    # slot 0 ran seeds 0 then 2: after the last step its context is the last K steps of episode 2 only
    assert policy.steps.tolist() == [STEPS, STEPS]
    k = policy.context
    assert policy.timesteps[0].tolist() == list(range(STEPS - k, STEPS)) and policy.mask.all()
    np.testing.assert_array_equal(policy.actions[0], res[2]["actions"][-k:])
    # each slot's return-to-go is the target minus its own episode's rewards
    assert policy.returns_to_go[0] == pytest.approx(50.0 - res[2]["return"], abs=1e-6)
    assert policy.returns_to_go[1] == pytest.approx(50.0 - res[1]["return"], abs=1e-6)
    # the same seed alone gives the same actions
    alone = _rollouts(make_policy(str(dt), precision="bf16", target_return=50.0), [jobs[2]], n_envs=1)
    np.testing.assert_array_equal(alone[0]["actions"], res[2]["actions"])


def test_scripted_pursuit_in_lockstep_matches_sequential():
    """A stochastic scripted driver (its noise seeded per episode) gives the same returns in lockstep."""
    cfg = dict(policy="pursuit:skill=0.5", episodes=4, seed=5, max_steps=60)
    seq = evaluate(EvalConfig(**cfg, envs_per_worker=1))
    bat = evaluate(EvalConfig(**cfg, envs_per_worker=3))
    assert seq["seeds"] == bat["seeds"] == draw_seeds(5, 4)
    assert bat["returns"] == seq["returns"] and len(set(seq["returns"])) == 4
    assert (seq["envs_per_worker"], bat["envs_per_worker"]) == (1, 3)


@pytest.mark.slow
def test_cli_batched_over_two_workers_matches_in_process_sequential(tiny_dt, tmp_path):
    dt, _, _ = tiny_dt
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(dt), "--episodes", "4", "--max-steps", str(STEPS), "--workers", "2",
                 "--envs-per-worker", "2", "--precision", "bf16", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert (res["workers"], res["envs_per_worker"], res["precision"]) == (2, 2, "bf16")
    seq = evaluate(EvalConfig(policy=str(dt), episodes=4, max_steps=STEPS, envs_per_worker=1, precision="bf16"))
    assert res["seeds"] == seq["seeds"] and res["returns"] == seq["returns"]


def test_batched_eval_keeps_the_seed_checks(tiny_dt, tmp_path):
    dt, _, _ = tiny_dt
    seeds = draw_seeds(9, 3)
    with pytest.raises(UsageError, match="excluded"):
        evaluate(EvalConfig(policy=str(dt), episodes=3, seed=9, max_steps=5, exclude_seeds={seeds[1]}))
    # a checkpoint trained on one of the seeds is refused
    copy = tmp_path / "dt_copy"
    shutil.copytree(dt, copy)
    config = json.loads((copy / "config.json").read_text())
    config["train_seeds"] = list(config.get("train_seeds", [])) + [seeds[2]]
    (copy / "config.json").write_text(json.dumps(config))
    with pytest.raises(UsageError, match="training data"):
        evaluate(EvalConfig(policy=str(copy), episodes=3, seed=9, max_steps=5, envs_per_worker=3))
    with pytest.raises(UsageError, match="--envs-per-worker"):
        evaluate(EvalConfig(policy="random", episodes=1, envs_per_worker=0))


def test_eval_encoder_flag_is_hash_checked(tiny_dt, tmp_path, capsys):
    dt, vae, other = tiny_dt
    # the right encoder from another folder (same content hash) is accepted
    moved = tmp_path / "elsewhere" / "vae"
    shutil.copytree(vae, moved)
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(dt), "--encoder", str(moved), "--episodes", "1", "--max-steps", "5",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["lengths"] == [5]
    capsys.readouterr()
    # another encoder is refused in one line before anything runs
    assert main(["eval", "--policy", str(dt), "--encoder", str(other), "--episodes", "1", "--max-steps", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ldt eval: error:") and "refusing to mix" in err[0]
    # --encoder on a policy without one
    assert main(["eval", "--policy", "random", "--encoder", str(vae), "--episodes", "1", "--max-steps", "5"]) == 2
    assert "--encoder applies to latent policy checkpoints" in capsys.readouterr().err


def test_latents_stay_float32_under_bf16(tiny_dt):
    dt, _, _ = tiny_dt
    policy = make_policy(str(dt), precision="bf16")
    assert policy.precision == "bf16"
    frames = np.random.default_rng(0).integers(0, 256, (3, 96, 96, 3), dtype=np.uint8)
    z = policy.encode(frames)
    assert z.dtype == np.float32 and z.shape == (3, policy.encoder.latent_dim) and np.isfinite(z).all()
    fp32 = make_policy(str(dt), precision="fp32").encode(frames)
    # bf16 compute, float32 storage: close to the float32 latents, not equal to them
    assert np.abs(z - fp32).max() < 0.05 * (np.abs(fp32).max() + 1e-6) and not np.array_equal(z, fp32)


def test_jobs_are_split_evenly_over_the_workers():
    from ldt.evaluation.loop import _chunks

    jobs = list(range(50))
    chunks = _chunks(jobs, workers=2, per_worker=16)
    assert [len(c) for c in chunks] == [13, 13, 13, 11] and sum(chunks, []) == jobs
    assert [len(c) for c in _chunks(list(range(20)), 2, 16)] == [10, 10]
    assert [len(c) for c in _chunks(list(range(3)), 2, 1)] == [1, 1, 1]  # one env per worker: one job a task


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_a_frame_encodes_to_the_same_latent_alone_or_in_a_batch(tiny_dt, precision):
    """What batched == sequential rests on: the encoder's row for a frame does not depend on the batch size."""
    dt, _, _ = tiny_dt
    policy = make_policy(str(dt), precision=precision)
    frames = np.random.default_rng(1).integers(0, 256, (5, 96, 96, 3), dtype=np.uint8)
    batch = policy.encode(frames)
    for i in range(5):
        np.testing.assert_array_equal(policy.encode(frames[i:i + 1])[0], batch[i])
    np.testing.assert_array_equal(policy.encode(frames[:2]), batch[:2])
