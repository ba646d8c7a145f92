"""DT / BC / BC-MLP: they learn a tiny dataset's actions, checkpoints round-trip and resume, and drive the env."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from latent_data import write_latent_dataset
from safetensors.torch import load_file

from ldt.models.bc import BCMLP, BCConfig, BCMLPConfig, BCTransformer
from ldt.cli.main import main
from ldt.data.contracts import ContractError, folder_hash
from ldt.models.dt import DecisionTransformer, DTConfig, Reinformer, ReinformerConfig
from ldt.policies.latent_policy import load_latent_model
from ldt.training.offline import train
from ldt.data.windows import LatentEpisodes

FAST = {"lr": 1e-3, "steps": 150, "warmup_steps": 10}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_latent_dataset(tmp_path_factory.mktemp("d") / "lat", [300, 200, 250, 150], dim=16)


def _action_mse(model, episodes, n=512) -> tuple[float, float]:
    """(model's action MSE, the mean-action predictor's) over real steps of n random windows."""
    batch = episodes.sample(np.random.default_rng(123), n, model.config.context, as_torch=True)
    with torch.no_grad():
        pred = model.head.to_action(model(batch))
    m = batch["mask"]
    target = batch["actions"][m]
    mean = torch.from_numpy(episodes.actions.mean(0))
    return float(((pred[m] - target) ** 2).mean()), float(((mean - target) ** 2).mean())


@pytest.mark.slow
@pytest.mark.parametrize("model_type", ["dt", "bc", "bc-mlp"])
def test_models_learn_the_actions_far_better_than_a_mean_predictor(dataset, tmp_path, model_type):
    out = tmp_path / model_type
    if model_type == "dt":  # through the CLI once
        assert main(["train", "dt", "--dataset", str(dataset), "--out", str(out), "--preset", "tiny",
                     "--lr", "1e-3", "--steps", "150", "--warmup-steps", "10"]) == 0
    else:
        train(model_type, str(dataset), out, preset="tiny", overrides=FAST, progress=False)
    model, _ = load_latent_model(str(out))
    mse, chance = _action_mse(model, LatentEpisodes.load(str(dataset)))
    assert mse < 0.25 * chance, f"{model_type}: action MSE {mse:.4f} vs mean predictor {chance:.4f}"
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert list((out / "logs").rglob("events.out.tfevents.*")), "no TensorBoard log"


def test_checkpoint_records_the_contract(dataset, tmp_path):
    out = train("bc", str(dataset), tmp_path / "bc", preset="tiny", overrides={"steps": 3}, progress=False)
    config = json.loads((out / "config.json").read_text())
    meta = json.loads((dataset / "meta" / "ldt.json").read_text())
    ep = LatentEpisodes.load(str(dataset))
    assert config["model_type"] == "bc"
    assert config["dataset"] == {"repo_id": str(dataset.resolve()), "revision": None, "local": True}
    assert config["encoder"] == meta["encoder"] and config["transform"] == meta["transform"]
    assert config["target_return"] == pytest.approx(float(ep.episode_returns().max()))
    assert config["train_seeds"] == [1000, 1001, 1002, 1003]
    assert config["state_dim"] == 16 and config["context"] == 8  # tiny preset
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlibrary_name: ldt") and str(dataset) in card
    # the card shows the Python API loop, naming this checkpoint
    assert 'ldt.load_policy("ID_OR_DIR")' in card and "policy.select_action(obs, reward)" in card
    # the state statistics travel in the weights
    weights = load_file(out / "model.safetensors")
    mean, std = ep.state_stats()
    np.testing.assert_allclose(weights["state_mean"].numpy(), mean, rtol=1e-6)
    np.testing.assert_allclose(weights["state_std"].numpy(), std, rtol=1e-6)
    # a policy filter is recorded, and trains on that policy's episodes only
    out2 = train("dt", str(dataset), tmp_path / "dt1", preset="tiny", overrides={"steps": 2}, policies=[1],
                 target_return=123.0, progress=False)
    c2 = json.loads((out2 / "config.json").read_text())
    assert c2["policies"] == [1] and c2["target_return"] == 123.0
    assert c2["train_seeds"] == [1000, 1001, 1002, 1003]  # all seeds: evaluation must avoid every one


@pytest.mark.parametrize("make", [
    lambda: DecisionTransformer(DTConfig(state_dim=16, hidden_size=32, context=6)),
    lambda: DecisionTransformer(DTConfig(state_dim=16, hidden_size=32, context=6, action_mode="discrete")),
    lambda: BCTransformer(BCConfig(state_dim=16, hidden_size=32, context=6)),
    lambda: BCTransformer(BCConfig(state_dim=16, hidden_size=32, context=6, tokens="state")),
    lambda: BCMLP(BCMLPConfig(state_dim=16, hidden_size=32, window=6, context=3)),
    lambda: Reinformer(ReinformerConfig(state_dim=16, hidden_size=32, context=6, eval_contexts=[6, 3])),
], ids=["dt", "dt-discrete", "bc", "bc-states", "bc-mlp", "reinformer"])
def test_from_pretrained_round_trip_gives_identical_outputs(tmp_path, make, dataset):
    torch.manual_seed(0)
    model = make()
    model.set_state_stats(np.arange(16) * 0.1, np.linspace(0.5, 2.0, 16))
    model.eval()
    batch = LatentEpisodes.load(str(dataset)).sample(np.random.default_rng(0), 32, 6, as_torch=True)
    model.save_pretrained(tmp_path / "ck")
    loaded = type(model).from_pretrained(str(tmp_path / "ck"), strict=True)
    assert loaded.config == model.config
    with torch.no_grad():
        assert torch.equal(model(batch), loaded(batch))
        if hasattr(model, "reference_forward"):  # the pruned forward computes the plain one's numbers
            torch.testing.assert_close(model(batch), model.reference_forward(batch), rtol=1e-5, atol=1e-6)
    a = model.act(batch)
    assert a.shape == (32, 3) and torch.all(a[:, 0].abs() <= 1) and torch.all((a[:, 1:] >= 0) & (a[:, 1:] <= 1))


def test_resume_continues_exactly_where_it_stopped(dataset, tmp_path):
    over = {"steps": 30, "save_every": 1000, "warmup_steps": 3}  # the warm-up is fixed when a run starts
    straight = train("dt", str(dataset), tmp_path / "a", preset="tiny", overrides=over, progress=False)
    part = train("dt", str(dataset), tmp_path / "b", preset="tiny", overrides={**over, "steps": 15}, progress=False)
    assert main(["train", "dt", "--dataset", str(dataset), "--out", str(part), "--resume", "--steps", "30"]) == 0
    wa, wb = load_file(straight / "model.safetensors"), load_file(part / "model.safetensors")
    assert wa.keys() == wb.keys()
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=1e-5, atol=1e-6, msg=k)
    assert json.loads((part / "config.json").read_text())["steps"] == 30
    # refusals: a finished folder without --resume, and --resume with nothing to resume
    assert main(["train", "dt", "--dataset", str(dataset), "--out", str(straight)]) == 2
    assert main(["train", "dt", "--dataset", str(dataset), "--out", str(tmp_path / "empty"), "--resume"]) == 2
    assert main(["train", "bc", "--dataset", str(dataset), "--out", str(straight), "--resume"]) == 2


@pytest.fixture(scope="module")
def vae_setup(tmp_path_factory):
    """An untrained tiny VAE checkpoint, a D=256 latent dataset pinned to it, and a DT / BC-MLP on it."""
    from ldt.models.vae import VAEGAN, preset_config

    base = tmp_path_factory.mktemp("v")
    torch.manual_seed(0)
    vae = VAEGAN(preset_config("tiny"))
    vae.save_pretrained(base / "vae")
    torch.manual_seed(1)
    VAEGAN(preset_config("tiny")).save_pretrained(base / "other_vae")
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    lat = write_latent_dataset(base / "lat", [40, 30], dim=vae.latent_dim, encoder=encoder)
    dt = train("dt", str(lat), base / "dt", preset="tiny", overrides={"steps": 5, "context": 4}, progress=False)
    mlp = train("bc-mlp", str(lat), base / "mlp", preset="tiny", overrides={"steps": 5, "context": 2}, progress=False)
    return base, dt, mlp


def test_latent_policy_drives_the_real_env(vae_setup):
    from ldt.env.factory import make_env
    from ldt.policies import make_policy

    base, dt, mlp = vae_setup
    env = make_env("exact")
    for ckpt in (dt, mlp):
        policy = make_policy(str(ckpt))  # a checkpoint folder dispatches to the latent policy
        assert policy.describe()["model_type"] == ("dt" if ckpt == dt else "bc-mlp")
        obs, _ = env.reset(seed=7)
        policy.reset(env, 7)
        target = policy.target_return
        earned = 0.0
        for t in range(6):
            action = policy.act(obs, env)
            assert action.dtype == np.float32 and action.shape == (3,)
            assert -1 <= action[0] <= 1 and 0 <= action[1] <= 1 and 0 <= action[2] <= 1
            obs, reward, terminated, truncated, _ = env.step(action)
            policy.observe(reward)
            earned += reward
        # the DT's conditioning shrinks by each reward; the context keeps the last K steps
        assert policy.return_to_go == pytest.approx(target - earned, abs=1e-4)
        k = policy.context
        assert policy.mask.sum() == min(6, k) and policy.timesteps[0, -1] == 5
        np.testing.assert_allclose(policy.rtg[0, -1, 0], target - earned + reward, rtol=1e-5)
    env.close()
    # an explicit override of the target return is used
    assert make_policy(str(dt), target_return=42.0).target_return == 42.0


def test_a_different_encoder_is_refused(vae_setup):
    from ldt.policies.latent_policy import load_latent_policy

    base, dt, _ = vae_setup
    with pytest.raises(ContractError, match="refusing to mix"):
        load_latent_policy(str(dt), encoder=str(base / "other_vae"))
    assert load_latent_policy(str(dt), encoder=str(base / "vae")).encoder.latent_dim == 256


def test_use_state_appends_the_telemetry_and_is_off_by_default(vae_setup, dataset, tmp_path, capsys):
    """`--use-state`: observation.state (7 floats) joins each latent, recorded in config.json and normalised with
    it; a dataset without the column is refused in one line; the default run reads latents only; the checkpoint
    evaluates online from the env's telemetry."""
    from ldt.data.contracts import STATE_KEY

    base, default_dt, _ = vae_setup
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    lat = write_latent_dataset(tmp_path / "lat_state", [40, 30], dim=256, encoder=encoder, state=True)
    ck = tmp_path / "dt_state"
    assert main(["train", "dt", "--dataset", str(lat), "--out", str(ck), "--preset", "tiny", "--steps", "3",
                 "--context", "4", "--use-state"]) == 0
    config = json.loads((ck / "config.json").read_text())
    assert config["use_state"] is True and config["state_dim"] == 256 + 7
    weights = load_file(str(ck / "model.safetensors"))
    ep = LatentEpisodes.load(str(lat), use_state=True)
    assert ep.latent_dim == 256 and ep.input_dim == 263
    assert weights["state_mean"].shape == (263,)  # the telemetry's statistics travel with the latents'
    np.testing.assert_allclose(weights["state_mean"].numpy(), ep.states.mean(0), rtol=1e-4, atol=1e-5)
    model, _ = load_latent_model(str(ck))
    assert model.embed["state"].in_features == 263
    # the default: latents only, even on a dataset that has the state column
    plain = train("dt", str(lat), tmp_path / "dt_plain", preset="tiny", overrides={"steps": 2, "context": 4},
                  progress=False)
    plain_config = json.loads((plain / "config.json").read_text())
    assert plain_config["use_state"] is False and plain_config["state_dim"] == 256
    assert LatentEpisodes.load(str(lat)).input_dim == 256
    # a dataset without observation.state: one line naming it, and no checkpoint folder left behind
    capsys.readouterr()
    assert main(["train", "bc", "--dataset", str(dataset), "--out", str(tmp_path / "refused"), "--preset", "tiny",
                 "--steps", "2", "--use-state"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and STATE_KEY in err[0] and str(dataset) in err[0]
    assert not (tmp_path / "refused").exists()
    # online: ldt eval builds latent + car_telemetry(env) per step
    res = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ck), "--episodes", "1", "--max-steps", "5", "--out", str(res)]) == 0
    assert json.loads(res.read_text())["lengths"] == [5]
