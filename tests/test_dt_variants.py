"""DTs that can exceed their data: QDT relabelling, Reinformer (+ Elastic history search), validation-seed
target choice; and the training knobs every method shares (warm-up, epochs, bf16)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from latent_data import write_latent_dataset

from ldt.cli.main import main
from ldt.data.contracts import folder_hash, read_columns
from ldt.models.dt import DTConfig, Reinformer, ReinformerConfig, expectile_loss
from ldt.policies.latent_policy import load_latent_model
from ldt.data.relabel import ValueConfig, fit_value, relabel_dataset, relabel_returns
from ldt.training.offline import train
from ldt.data.windows import LatentEpisodes


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_latent_dataset(tmp_path_factory.mktemp("d") / "lat", [300, 200, 250, 150], dim=16)


# ---- QDT relabelling -----------------------------------------------------------------------------
def test_relabelled_return_to_go_of_a_hand_made_episode_equals_the_hand_computed_column():
    # episode 0: rewards 1, 2, 3, 4 and V(s_t) = 0, 10, 0, 5 (V(s_0) is never used: no step leads to s_0)
    #   R_3 = 4;  R_2 = 3 + max(4, V(s_3)=5) = 8;  R_1 = 2 + max(8, V(s_2)=0) = 10;  R_0 = 1 + max(10, V(s_1)=10) = 11
    # episode 1: rewards 5, -1 and V = 100, 0: R_1 = -1; R_0 = 5 + max(-1, 0) = 5 (its own V(s_0) = 100 unused,
    # and episode 0's last step does not bootstrap from episode 1's first state)
    rewards = np.array([1, 2, 3, 4, 5, -1], np.float32)
    values = np.array([0, 10, 0, 5, 100, 0], np.float64)
    episode = np.array([0, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(relabel_returns(rewards, values, episode), [11, 10, 8, 4, 5, -1])
    # with V below every realised return the column is the plain return-to-go
    np.testing.assert_array_equal(relabel_returns(rewards, np.full(6, -1e9), episode), [10, 9, 7, 4, 4, -1])


def test_relabel_writes_a_new_column_lerobot_reads_back_and_dt_trains_on_it(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = write_latent_dataset(tmp_path / "src", [12, 9, 7], dim=4, hand_made=True)

    def value_fn(states):  # hand-made latents are 100 * episode + t: V(s) = 50 - t, a known function of s
        return 50.0 - (states[:, 0] % 100)

    out = tmp_path / "relabelled"
    summary = relabel_dataset(str(src), out, column="rtg_qdt", value_fn=value_fn, progress=False)
    # the hand-computed column: rewards e + t, V(s_{t+1}) = 50 - (t + 1), backwards per episode
    expected = []
    for e, length in enumerate([12, 9, 7]):
        col, nxt = [0.0] * length, float(e + length - 1)
        col[-1] = nxt
        for t in range(length - 2, -1, -1):
            nxt = (e + t) + max(nxt, 50.0 - (t + 1))
            col[t] = nxt
        expected += col
    ds = LeRobotDataset("local/relabelled", root=out)
    got = np.array([float(ds.hf_dataset[i]["rtg_qdt"]) for i in range(len(ds))])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4)
    # the original column is untouched (hand-made: 50 + 100 e - t), stats exist for the new one
    old = read_columns(out, ["return_to_go"])["return_to_go"]
    np.testing.assert_array_equal(old, read_columns(src, ["return_to_go"])["return_to_go"])
    assert ds.meta.stats["rtg_qdt"]["max"][0] == pytest.approx(max(expected), abs=1e-3)
    meta = json.loads((out / "meta" / "ldt.json").read_text())
    assert meta["kind"] == "latent" and meta["relabel"]["column"] == "rtg_qdt"
    assert meta["relabel"]["value"]["kind"] == "given" and meta["parent"]["repo_id"] == str(src)
    assert meta["encoder"] == json.loads((src / "meta" / "ldt.json").read_text())["encoder"]
    assert "rtg_qdt" in (out / "README.md").read_text()
    assert summary["episodes"] == 3 and summary["frames"] == 28
    from ldt.core.runs import read_marker

    assert read_marker(out)["kind"] == "relabel"  # the folder says which verb made it
    # a DT on the relabelled column: its return tokens and default target come from it
    ck = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(out), "--out", str(ck), "--preset", "tiny", "--steps", "3",
                 "--rtg-column", "rtg_qdt"]) == 0
    config = json.loads((ck / "config.json").read_text())
    assert config["rtg_column"] == "rtg_qdt"
    assert config["target_return"] == pytest.approx(max(expected[0], expected[12], expected[21]))
    ep = LatentEpisodes.load(str(out))
    from ldt.data.columns import load_rtg_column

    np.testing.assert_allclose(load_rtg_column(ep, "rtg_qdt"), expected, atol=1e-4)
    # refusals, one line each: an unknown column, an existing --out
    assert main(["train", "dt", "--dataset", str(out), "--out", str(tmp_path / "dt2"), "--rtg-column", "nope"]) == 2
    assert main(["relabel", "--dataset", str(src), "--out", str(out)]) == 2


@pytest.mark.slow
def test_relabel_verb_fits_an_expectile_value_and_raises_weak_episodes(tmp_path, dataset):
    out = tmp_path / "qdt"
    assert main(["relabel", "--dataset", str(dataset), "--out", str(out), "--value-steps", "200"]) == 0
    meta = json.loads((out / "meta" / "ldt.json").read_text())
    assert meta["relabel"]["value"]["kind"] == "expectile-mlp" and meta["relabel"]["value"]["expectile"] == 0.9
    cols = read_columns(out, ["return_to_go", "return_to_go_qdt"])
    # max(R_{t+1}, V) >= R_{t+1}: relabelled returns never fall below the realised ones
    assert np.all(cols["return_to_go_qdt"] >= cols["return_to_go"] - 1e-3)
    assert np.mean(cols["return_to_go_qdt"] > cols["return_to_go"] + 1e-3) > 0.1


# ---- expectile regression ------------------------------------------------------------------------
def _numpy_expectile(y: np.ndarray, tau: float) -> float:
    """The tau-expectile m of a sample: tau * E[(y - m)+] = (1 - tau) * E[(m - y)+], by bisection."""
    lo, hi = float(y.min()), float(y.max())
    for _ in range(100):
        m = 0.5 * (lo + hi)
        if tau * np.maximum(y - m, 0).mean() > (1 - tau) * np.maximum(m - y, 0).mean():
            lo = m
        else:
            hi = m
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("tau", [0.5, 0.9, 0.99])
def test_expectile_loss_is_minimised_at_the_known_expectile(tau):
    y = np.random.default_rng(0).uniform(0.0, 1.0, 20_000)
    expected = _numpy_expectile(y, tau)
    # U(0, 1) in closed form: tau (1 - m)^2 = (1 - tau) m^2  ->  m = sqrt(tau) / (sqrt(tau) + sqrt(1 - tau))
    closed = np.sqrt(tau) / (np.sqrt(tau) + np.sqrt(1 - tau))
    assert expected == pytest.approx(closed, abs=0.01)  # 0.5, 0.75, 0.909
    m = torch.zeros((), requires_grad=True)
    opt = torch.optim.LBFGS([m], lr=1, max_iter=100, line_search_fn="strong_wolfe")
    target = torch.from_numpy(y).float()

    def closure():
        opt.zero_grad()
        loss = expectile_loss(m.expand_as(target), target, tau)
        loss.backward()
        return loss

    opt.step(closure)
    assert float(m.detach()) == pytest.approx(expected, abs=1e-3)


def test_value_fit_on_one_state_gives_the_returns_expectile():
    # all states equal: V can only be a constant, the 0.9-expectile of the returns (uniform 0..1000 -> 750)
    returns = np.random.default_rng(1).uniform(0, 1000, 4000).astype(np.float32)
    model, fit = fit_value(np.zeros((4000, 4), np.float32), returns, ValueConfig(expectile=0.9, steps=300, lr=1e-2,
                                                                                batch_size=512, hidden_size=32))
    with torch.no_grad():
        v = float(model(torch.zeros(1, 4))[0]) * 1000
    assert v == pytest.approx(_numpy_expectile(returns.astype(np.float64), 0.9), abs=15)  # 750 ± 2%
    assert fit["final_loss"] < fit["first_loss"]


# ---- Reinformer (+ Elastic-DT history search) ------------------------------------------------------
@pytest.mark.slow
def test_reinformer_learns_actions_and_an_upper_expectile_of_the_return(dataset, tmp_path):
    out = train("reinformer", str(dataset), tmp_path / "r", preset="tiny",
                overrides={"steps": 300, "lr": 1e-3}, progress=False)
    model, _ = load_latent_model(str(out))
    assert isinstance(model, Reinformer) and model.config.expectile == 0.99
    ep = LatentEpisodes.load(str(dataset))
    batch = ep.sample(np.random.default_rng(5), 512, model.config.context, as_torch=True)
    with torch.no_grad():
        actions, returns = model(batch, with_returns=True)
    m = batch["mask"]
    mse = float(((model.head.to_action(actions)[m] - batch["actions"][m]) ** 2).mean())
    chance = float(((torch.from_numpy(ep.actions.mean(0)) - batch["actions"][m]) ** 2).mean())
    assert mse < 0.35 * chance, (mse, chance)  # measured 0.28 at 300 steps, 0.20 at 500
    # tau = 0.99: the predicted return lies above most realised returns-to-go (a median predictor: about half)
    above = float((returns[m] * 1000 >= batch["returns_to_go"][..., 0][m]).float().mean())
    assert above > 0.8, above


def test_elastic_search_conditions_on_the_history_with_the_highest_predicted_return():
    torch.manual_seed(0)
    model = Reinformer(ReinformerConfig(state_dim=8, hidden_size=32, context=6, eval_contexts=[6, 3, 1]))
    model.eval()
    g = torch.Generator().manual_seed(0)
    batch = {"states": torch.randn(5, 6, 8, generator=g), "actions": torch.rand(5, 6, 3, generator=g),
             "returns_to_go": torch.randn(5, 6, 1, generator=g), "timesteps": torch.arange(6).repeat(5, 1) + 40,
             "mask": torch.ones(5, 6, dtype=torch.bool)}
    action, rtg = model.act_with_return(batch)
    per_history = []
    for n in (6, 3, 1):  # each history by hand: the earliest 6 - n steps masked as left padding
        mask = batch["mask"].clone()
        mask[:, : 6 - n] = False
        _, r = model(dict(batch, mask=mask), with_returns=True)
        per_history.append(r[:, -1] * 1000)
    per_history = torch.stack(per_history)                                              # (3, B)
    torch.testing.assert_close(rtg, per_history.max(0).values)
    # the action is read with that prediction in the current return slot, from the chosen history
    best = per_history.argmax(0)
    for b in range(5):
        mask = batch["mask"][b:b + 1].clone()
        mask[:, : 6 - (6, 3, 1)[best[b]]] = False
        r = batch["returns_to_go"][b:b + 1].clone()
        r[0, -1, 0] = rtg[b]
        one = {k: v[b:b + 1] for k, v in batch.items()}
        want = model.head.to_action(model(dict(one, mask=mask, returns_to_go=r))[:, -1])
        torch.testing.assert_close(action[b:b + 1], want)
    # without a search, the full context alone
    model.config.eval_contexts = []
    _, full = model(batch, with_returns=True)
    torch.testing.assert_close(model.act_with_return(batch)[1], full[:, -1] * 1000)


def test_history_dropout_masks_only_the_oldest_steps():
    model = Reinformer(ReinformerConfig(state_dim=4, hidden_size=16, context=8, history_dropout=1.0))
    mask = torch.ones(64, 8, dtype=torch.bool)
    mask[0, :3] = False  # an episode start keeps its padding
    out = model.training_batch({"mask": mask}, torch.Generator().manual_seed(0))["mask"]
    kept = out.sum(1)
    assert kept.min() >= 1 and len(set(kept.tolist())) > 3
    assert torch.all(out[:, -1]) and not torch.any(out[0, :3])
    for row in out:  # a suffix: once True, True to the end
        first = int(row.int().argmax())
        assert torch.all(row[first:])


@pytest.fixture(scope="module")
def vae_setup(tmp_path_factory):
    """An untrained tiny VAE and a D=256 latent dataset pinned to it (as in test_dt_bc)."""
    from ldt.models.vae import VAEGAN, preset_config

    base = tmp_path_factory.mktemp("v")
    torch.manual_seed(0)
    VAEGAN(preset_config("tiny")).save_pretrained(base / "vae")
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    lat = write_latent_dataset(base / "lat", [40, 30], dim=256, encoder=encoder)
    return base, lat


def test_reinformer_trains_saves_loads_and_evaluates_through_ldt_eval(vae_setup, tmp_path):
    from ldt.env.factory import make_env
    from ldt.policies import make_policy

    base, lat = vae_setup
    ck = tmp_path / "reinformer"
    assert main(["train", "reinformer", "--dataset", str(lat), "--out", str(ck), "--preset", "tiny",
                 "--steps", "5", "--context", "4", "--eval-contexts", "4,2", "--history-dropout", "0.3"]) == 0
    config = json.loads((ck / "config.json").read_text())
    assert config["model_type"] == "reinformer" and config["eval_contexts"] == [4, 2]
    assert "reinformer" in (ck / "README.md").read_text()
    res = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ck), "--episodes", "2", "--max-steps", "15", "--out", str(res)]) == 0
    result = json.loads(res.read_text())
    assert result["episodes"] == 2 and all(n == 15 for n in result["lengths"])
    # the context holds the model's own predictions as return tokens, not a target minus rewards
    policy = make_policy(str(ck))
    env = make_env("exact")
    obs, _ = env.reset(seed=11)
    policy.reset(env, 11)
    for _ in range(3):
        action = policy.act(obs, env)
        obs, reward, *_ = env.step(action)
        policy.observe(reward)
    batch = {k: torch.from_numpy(v) for k, v in (("states", policy.states), ("actions", policy.actions),
                                                  ("returns_to_go", policy.rtg), ("timesteps", policy.timesteps),
                                                  ("mask", policy.mask))}
    from ldt.core.precision import autocast

    with autocast(policy.precision, "cpu"):  # the policy's own inference precision (bf16 where native)
        _, rtg = policy.model.act_with_return(batch)
    assert policy.rtg[0, -1, 0] == pytest.approx(float(rtg[0]), rel=1e-5)
    assert policy.rtg[0, -1, 0] != pytest.approx(policy.return_to_go, rel=1e-3)  # not target - earned
    env.close()


# ---- target return chosen on validation seeds ----------------------------------------------------
def test_target_chosen_on_validation_seeds_which_eval_then_refuses(vae_setup, tmp_path):
    from ldt.env.factory import draw_seeds

    base, lat = vae_setup
    ck = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(lat), "--out", str(ck), "--preset", "tiny", "--steps", "5",
                 "--context", "4", "--select-target", "100,900", "--val-episodes", "2", "--val-seed", "77",
                 "--val-max-steps", "10"]) == 0
    config = json.loads((ck / "config.json").read_text())
    assert config["val_seeds"] == draw_seeds(77, 2)
    search = config["target_search"]
    assert search["candidates"] == [100.0, 900.0] and len(search["means"]) == 2
    assert config["target_return"] == search["candidates"][int(np.argmax(search["means"]))]
    assert json.loads((ck / "training_state" / "config.json").read_text())["val_seeds"] == config["val_seeds"]
    # testing on a validation seed is refused (the same draw, or a longer one containing it)
    assert main(["eval", "--policy", str(ck), "--seed", "77", "--episodes", "1", "--max-steps", "5"]) == 2
    assert main(["eval", "--policy", str(ck), "--seed", "77", "--episodes", "3", "--max-steps", "5"]) == 2
    assert main(["eval", "--policy", str(ck), "--seed", "78", "--episodes", "1", "--max-steps", "5"]) == 0


def test_select_target_verb_on_a_finished_checkpoint(vae_setup, tmp_path, capsys):
    from ldt.env.factory import draw_seeds

    base, lat = vae_setup
    ck = train("dt", str(lat), tmp_path / "dt", preset="tiny", overrides={"steps": 2, "context": 4}, progress=False)
    argv = ["select-target", "--policy", str(ck), "--candidates", "100,900", "--episodes", "1", "--seed", "91",
            "--max-steps", "8"]
    assert main(argv) == 0 and main(argv) == 0  # a second search replaces the first
    config = json.loads((ck / "config.json").read_text())
    assert config["val_seeds"] == draw_seeds(91, 1) and config["target_search"]["candidates"] == [100.0, 900.0]
    assert config["target_return"] in (100.0, 900.0)
    assert json.loads((ck / "training_state" / "config.json").read_text())["target_return"] == config["target_return"]
    assert (ck / "README.md").read_text().count("## Target return (chosen on validation seeds)") == 1
    assert main(["eval", "--policy", str(ck), "--seed", "91", "--episodes", "1", "--max-steps", "3"]) == 2
    # bad input: a model without a target, a folder that is no checkpoint, candidates that are not numbers
    bc = train("bc", str(lat), tmp_path / "bc", preset="tiny", overrides={"steps": 2, "context": 4}, progress=False)
    before = (bc / "config.json").read_bytes()
    capsys.readouterr()
    assert main(["select-target", "--policy", str(bc), "--candidates", "100"]) == 2
    assert "'bc' is not conditioned on a target return" in capsys.readouterr().err
    assert (bc / "config.json").read_bytes() == before
    assert main(["select-target", "--policy", str(tmp_path), "--candidates", "100"]) == 2
    assert "not a checkpoint folder" in capsys.readouterr().err
    assert main(["select-target", "--policy", str(ck), "--candidates", "100,abc"]) == 2
    assert "comma-separated numbers" in capsys.readouterr().err


def test_eval_refusal_names_the_validation_seeds(vae_setup, tmp_path, capsys):
    base, lat = vae_setup
    ck = train("dt", str(lat), tmp_path / "dt", preset="tiny", overrides={"steps": 2, "context": 4}, progress=False)
    config = json.loads((ck / "config.json").read_text())
    from ldt.env.factory import draw_seeds

    config["val_seeds"] = draw_seeds(5, 1)
    (ck / "config.json").write_text(json.dumps(config))
    assert main(["eval", "--policy", str(ck), "--seed", "5", "--episodes", "1", "--max-steps", "3"]) == 2
    assert "validation seeds" in capsys.readouterr().err


# ---- training length, warm-up, precision -----------------------------------------------------------
def test_warmup_is_a_fraction_of_the_steps_so_a_short_run_trains_from_its_first_step(dataset, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # the defaults (the paper's 10k warm-up of 100k steps) and the presets keep their schedules
    assert DTConfig().resolved_warmup() == 10_000
    assert DTConfig(steps=200).resolved_warmup() == 20 and DTConfig(steps=2500).resolved_warmup() == 250
    assert DTConfig(steps=5).resolved_warmup() == 1
    assert DTConfig(steps=50, warmup_steps=500).resolved_warmup() == 50  # capped by the run
    # `--steps 5` without a preset: lr is the full lr from the first step (it used to be lr / 10000)
    out = train("dt", str(dataset), tmp_path / "short", overrides={"steps": 5, "log_every": 1, "hidden_size": 32,
                                                                   "n_layer": 1, "context": 4}, progress=False)
    config = json.loads((out / "config.json").read_text())
    assert config["warmup_steps"] == 1 and config["warmup_fraction"] == 0.1
    acc = EventAccumulator(str(out / "logs" / "train"))
    acc.Reload()
    lrs = [e.value for e in acc.Scalars("train/lr")]
    assert len(lrs) == 5 and all(lr == pytest.approx(config["lr"]) for lr in lrs)
    # and the run learns from its first steps: 2 and 5 steps end at different losses
    two = train("dt", str(dataset), tmp_path / "two", overrides={"steps": 2, "log_every": 1, "hidden_size": 32,
                                                                 "n_layer": 1, "context": 4}, progress=False)
    acc2 = EventAccumulator(str(two / "logs" / "train"))
    acc2.Reload()
    first_two = [e.value for e in acc2.Scalars("train/loss")]
    five = [e.value for e in acc.Scalars("train/loss")]
    assert first_two == pytest.approx(five[:2], rel=1e-5)  # the same start
    assert five[-1] < five[0]


def test_epochs_size_the_run_in_passes_over_the_frames(dataset, tmp_path):
    ck = tmp_path / "e"
    assert main(["train", "bc-mlp", "--dataset", str(dataset), "--out", str(ck), "--preset", "tiny",
                 "--epochs", "0.5"]) == 0
    config = json.loads((ck / "config.json").read_text())
    assert config["steps"] == 29 and config["epochs"] == 0.5  # ceil(0.5 * 900 frames / batch 16)
    assert "passes over the 900 frames" in (ck / "README.md").read_text()
    assert main(["train", "dt", "--dataset", str(dataset), "--out", str(tmp_path / "x"), "--steps", "3",
                 "--epochs", "1"]) == 2


@pytest.mark.slow
def test_bf16_training_ends_within_tolerance_of_fp32(dataset, tmp_path):
    """The same tiny run under bf16 autocast and in float32: final losses within 10% of each other (measured: 0.1%)."""
    finals = {}
    for precision in ("fp32", "bf16"):
        out = train("dt", str(dataset), tmp_path / precision, preset="tiny",
                    overrides={"steps": 150, "lr": 1e-3, "log_every": 25}, progress=False, precision=precision)
        config = json.loads((out / "config.json").read_text())
        assert config["precision"] == precision
        model, _ = load_latent_model(str(out))
        assert all(p.dtype == torch.float32 for p in model.parameters())  # master weights stay float32
        ep = LatentEpisodes.load(str(dataset))
        batch = ep.sample(np.random.default_rng(9), 512, model.config.context, as_torch=True)
        with torch.no_grad():
            finals[precision] = float(model.loss(batch))
    chance = float(((ep.actions - ep.actions.mean(0)) ** 2).mean())
    assert finals["fp32"] < 0.3 * chance and finals["bf16"] < 0.3 * chance
    assert abs(finals["bf16"] - finals["fp32"]) <= 0.02 * finals["fp32"], finals  # measured: 0.1%
    assert finals["bf16"] != finals["fp32"]  # the bf16 run really ran in bf16
