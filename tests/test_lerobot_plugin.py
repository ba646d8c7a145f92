"""ldt inside LeRobot: `--env.type=ldt_carracing` (the lerobot_env_ldt plugin) in lerobot-train and lerobot-eval,
and the same checkpoint in `ldt eval --policy lerobot:CKPT` and `ldt.load_policy`, on the same seed, same return."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ldt.cli.main import main
from ldt.env.factory import draw_seeds

BIN = Path(sys.executable).parent
EPISODE = 80  # steps per evaluation episode: long enough for the policy's actions to move the return
EVAL_SEED = 5  # `ldt eval --seed`; lerobot's --seed is the first env seed it draws
TINY_ACT = ["--policy.type=act", "--policy.device=cpu", "--policy.pretrained_backbone_weights=null",
            "--policy.push_to_hub=false", "--policy.dim_model=32", "--policy.n_heads=2", "--policy.dim_feedforward=64",
            "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.use_vae=false",
            "--policy.chunk_size=4", "--policy.n_action_steps=4"]


def _env(tmp: Path) -> dict:
    # a fresh HF_HOME: nothing cached helps, nothing is downloaded (offline)
    return {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp / "hf_home"),
            "HF_LEROBOT_HOME": str(tmp / "hf_home" / "lerobot"), "OMP_NUM_THREADS": "1"}


def _run(cmd: list[str], tmp: Path) -> str:
    proc = subprocess.run(cmd, env=_env(tmp), capture_output=True, text=True, timeout=600, cwd=tmp)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    return log


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """ACT trained 4 steps by lerobot-train on an `ldt collect` dataset, evaluated in CarRacing by the run itself."""
    tmp = tmp_path_factory.mktemp("lerobot_plugin")
    data = tmp / "raw"
    assert main(["collect", "--behaviour", "pursuit:skill=1", "--behaviour", "random", "--episodes", "2",
                 "--max-steps", "16", "--seed", "4", "--out", str(data)]) == 0
    seed = draw_seeds(EVAL_SEED, 1)[0]
    log = _run([str(BIN / "lerobot-train"), "--dataset.repo_id=local/raw", f"--dataset.root={data}", *TINY_ACT,
                "--wandb.enable=false", "--steps=4", "--batch_size=2", "--num_workers=0", "--log_freq=1",
                "--save_freq=4", f"--output_dir={tmp / 'act'}", f"--seed={seed}",
                "--env.type=ldt_carracing", f"--env.episode_length={EPISODE}", "--env_eval_freq=4",
                "--eval.n_episodes=1", "--eval.batch_size=1"], tmp)
    found = re.findall(r"Suite overall aggregated: \{'avg_sum_reward': (-?[0-9.e+-]+)", log)
    assert len(found) == 1, log[-4000:]
    return {"tmp": tmp, "ckpt": tmp / "act" / "checkpoints" / "last" / "pretrained_model", "seed": seed,
            "train_return": float(found[0])}


def test_plugin_is_a_lerobot_env_distribution():
    # lerobot imports installed distributions by this prefix (register_third_party_plugins); ldt imports none of it
    assert importlib.metadata.distribution("lerobot_env_ldt").metadata["Name"].startswith("lerobot_env_")
    ldt_root = Path(__import__("ldt").__file__).parent
    imports = re.compile(r"^\s*(from|import)\s+lerobot_env_ldt", re.M)
    assert not [p for p in ldt_root.rglob("*.py") if imports.search(p.read_text())]


@pytest.mark.slow
def test_train_eval_and_ldt_eval_give_the_same_return(trained, monkeypatch):
    tmp, ckpt, seed = trained["tmp"], trained["ckpt"], trained["seed"]
    assert trained["train_return"] != 0.0
    _run([str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--policy.device=cpu", "--env.type=ldt_carracing",
          f"--env.episode_length={EPISODE}", "--eval.n_episodes=1", "--eval.batch_size=1", f"--seed={seed}",
          f"--output_dir={tmp / 'lerobot_eval'}"], tmp)
    info = json.loads((tmp / "lerobot_eval" / "eval_info.json").read_text())
    lerobot_return = info["overall"]["avg_sum_reward"]
    assert info["per_task"][0]["metrics"]["successes"] == [False]  # an 80-step episode finishes no lap
    # ldt eval with the plugin made unimportable (as if uninstalled): ldt needs none of it
    monkeypatch.setitem(sys.modules, "lerobot_env_ldt", None)
    out = tmp / "ldt_eval.json"
    assert main(["eval", "--policy", f"lerobot:{ckpt}", "--episodes", "1", "--seed", str(EVAL_SEED),
                 "--max-steps", str(EPISODE), "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["seeds"] == [seed] and res["lengths"] == [EPISODE] and res["policy"] == f"lerobot:{ckpt}"
    assert out.with_suffix(".png").is_file()
    assert res["returns"][0] == pytest.approx(lerobot_return, abs=1e-9)
    assert res["returns"][0] == pytest.approx(trained["train_return"], abs=1e-9)


@pytest.mark.slow
def test_eval_refuses_the_seeds_the_policy_was_trained_on(trained, capsys):
    # train_config.json names the dataset; its episodes' env seeds are draw_seeds(4)
    assert main(["eval", "--policy", f"lerobot:{trained['ckpt']}", "--episodes", "1", "--seed", "4"]) == 2
    assert "in the training data" in capsys.readouterr().err


@pytest.mark.slow
def test_load_policy_drives_a_plain_env_to_the_same_return(trained):
    import ldt
    from ldt.env.factory import make_env

    policy = ldt.load_policy(f"lerobot:{trained['ckpt']}")
    env = make_env("exact", max_episode_steps=EPISODE)
    obs, _ = env.reset(seed=trained["seed"])
    policy.reset(seed=trained["seed"], env=env)
    reward, done, total, actions = None, False, 0.0, []
    while not done:
        action = policy.select_action(obs, reward)
        actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, done = total + reward, terminated or truncated
    assert np.std(np.stack(actions), axis=0).max() > 1e-4  # the policy reacts to what it sees
    assert total == pytest.approx(trained["train_return"], abs=1e-9)


def test_bad_lerobot_specs_are_one_line_errors(tmp_path, capsys):
    assert main(["eval", "--policy", "lerobot:", "--episodes", "1"]) == 2
    assert "needs a checkpoint" in capsys.readouterr().err
    assert main(["eval", "--policy", f"lerobot:{tmp_path / 'missing'}", "--episodes", "1"]) == 2
    assert "missing" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["eval", "--policy", f"lerobot:{tmp_path / 'empty'}", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "not a LeRobot pretrained policy" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_train_lerobot_verb_and_the_benchmark_act_row(trained, tmp_path, capsys):
    from ldt.benchmark.presets import METHODS, PRESETS
    from ldt.benchmark.plan import plan
    from ldt.policies.lerobot_policy import load_lerobot_policy

    data, out = trained["tmp"] / "raw", tmp_path / "act"
    assert main(["train-lerobot", "act", "--dataset", str(data), "--out", str(out), "--preset", "tiny",
                 "--steps", "2", "--batch-size", "2", "--threads", "1"]) == 0
    policy = load_lerobot_policy(str(out))  # the output dir means its last checkpoint
    assert policy.config.dim_model == 32 and policy.config.chunk_size == 4
    assert main(["train-lerobot", "act", "--dataset", str(data), "--out", str(out), "--steps", "2"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train-lerobot", "act", "--dataset", str(tmp_path), "--out", str(tmp_path / "x"), "--steps", "2"]) == 2
    assert "not a LeRobotDataset" in capsys.readouterr().err
    # the benchmark's ACT row: lerobot-train on the raw data, scored by `ldt eval --policy lerobot:` on the test seeds
    facts = {"frames": 32, "seeds": [1], "best_return": 10.0, "behaviour": [], "raw": str(data)}
    cells = {c.id: c for c in plan(tmp_path / "bench", PRESETS["tiny"], [METHODS["act"]], facts, tmp_path, 7)}
    train, ev = cells["train/act/seed1"].argv, cells["eval/act/seed1"].argv
    assert train[:2] == ["train-lerobot", "act"] and train[train.index("--dataset") + 1] == str(data)
    assert train[train.index("--preset") + 1] == "tiny" and train[train.index("--seed") + 1] == "1"
    assert ev[ev.index("--policy") + 1] == f"lerobot:{tmp_path / 'bench' / 'runs' / 'act' / 'seed1'}"
    assert "act" not in PRESETS["cpu"].methods and "act" not in PRESETS["tiny"].methods  # opt-in: --methods act


@pytest.mark.slow
def test_lockstep_episodes_keep_their_own_action_queues(trained):
    # side by side, each env's copy of the policy has its own ACT chunk queue (weights shared): the same actions
    from ldt.env.factory import make_env
    from ldt.env.lockstep import run_lockstep
    from ldt.policies import make_policy

    policy = make_policy(f"lerobot:{trained['ckpt']}")
    jobs = [(s, None) for s in draw_seeds(EVAL_SEED, 3)]
    envs = [make_env("exact", max_episode_steps=30) for _ in jobs]
    side_by_side = run_lockstep(envs, policy, jobs, record_actions=True)
    one_by_one = [run_lockstep(envs[:1], policy, [job], record_actions=True)[0] for job in jobs]
    for a, b in zip(side_by_side, one_by_one):
        assert a["seed"] == b["seed"] and np.array_equal(a["actions"], b["actions"])
    assert not np.array_equal(side_by_side[0]["actions"], side_by_side[1]["actions"])


@pytest.mark.slow
def test_act_snapshots_are_chosen_on_validation_and_the_choice_refuses_its_seeds(trained, tmp_path, capsys):
    # the study's ACT chain: log-spaced snapshots of lerobot-train, chosen on validation seeds, tested elsewhere
    from ldt.env.factory import DEFAULT_VAL_SEED
    from ldt.policies.lerobot_policy import SELECTION, load_lerobot_policy

    run = tmp_path / "act"
    assert main(["train-lerobot", "act", "--dataset", str(trained["tmp"] / "raw"), "--out", str(run), "--preset",
                 "tiny", "--steps", "4", "--batch-size", "2", "--snapshots", "2", "--threads", "1"]) == 0
    snaps = sorted(p.name for p in (run / "snapshots").iterdir())
    assert snaps == ["step-0000002", "step-0000004"]
    # the snapshots keep the policies; of lerobot's checkpoints only the last (for --resume) stays
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["000004", "last"]
    # a rerun after the pruning (a kill between the two, or a finished run resumed) keeps the snapshots it has
    from ldt.training.lerobot import take_snapshots as _take_snapshots

    _take_snapshots(run, 4, 2)
    assert sorted(p.name for p in (run / "snapshots").iterdir()) == snaps
    assert main(["select-checkpoint", "--policy", str(run), "--episodes", "2", "--max-steps", "20",
                 "--renderer", "fast"]) == 0
    curve = json.loads((run / "validation.json").read_text())
    assert curve["steps"] == [2, 4] and curve["chosen_step"] in (2, 4) and len(curve["scores"]["2"]["returns"]) == 2
    selected = run / "selected"
    # LeRobot's own config.json is untouched (draccus reads no extra key); the choice sits beside it
    assert "val_seeds" not in json.loads((selected / "config.json").read_text())
    choice = json.loads((selected / SELECTION).read_text())
    assert choice["val_seeds"] == draw_seeds(DEFAULT_VAL_SEED, 2)
    assert choice["checkpoint_search"]["chosen_step"] == curve["chosen_step"]
    assert load_lerobot_policy(str(selected)).config.val_seeds == choice["val_seeds"]
    capsys.readouterr()
    assert main(["eval", "--policy", f"lerobot:{selected}", "--episodes", "1", "--seed", str(DEFAULT_VAL_SEED),
                 "--max-steps", "10"]) == 2
    assert "validation seeds" in capsys.readouterr().err
    out = tmp_path / "test.json"
    assert main(["eval", "--policy", f"lerobot:{selected}", "--episodes", "2", "--seed", str(EVAL_SEED),
                 "--max-steps", "20", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["seeds"] == draw_seeds(EVAL_SEED, 2)
    (selected / SELECTION).write_text("{not json")
    assert main(["eval", "--policy", f"lerobot:{selected}", "--episodes", "1", "--max-steps", "10"]) == 2
    assert SELECTION in capsys.readouterr().err
