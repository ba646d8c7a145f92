"""`ldt reproduce --preset tiny` end to end, and `ldt eval` on what it produced."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from ldt.cli.main import main
from ldt.env.factory import draw_seeds
from ldt.benchmark.reproduce import PRESETS


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "tiny"
    assert main(["reproduce", "--preset", "tiny", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_tiny_reproduction_writes_table3(tiny):
    preset = PRESETS["tiny"]
    text = (tiny / "results.md").read_text()
    assert "| policy | kind | episode return (mean ± std) | episodes |" in text
    for spec in preset.behaviour:
        res = json.loads((tiny / "eval" / f"{spec.replace(':', '_').replace('=', '_')}.json").read_text())
        assert res["episodes"] == preset.eval_episodes and len(res["returns"]) == preset.eval_episodes
        assert res["mean"] == pytest.approx(np.mean(res["returns"]))
        assert f"| {spec} | scripted | {res['mean']:.2f} ± {res['std']:.2f} | {preset.eval_episodes} |" in text
    for model in preset.offline:
        res = json.loads((tiny / "eval" / f"{model}.json").read_text())
        assert f"{res['mean']:.2f} ± {res['std']:.2f}" in text
        assert all(0 < n <= preset.eval_max_steps for n in res["lengths"])
    dt = json.loads((tiny / "eval" / "dt.json").read_text())
    assert "target_return" in dt
    assert (tiny / "returns.png").stat().st_size > 1000


@pytest.mark.slow  # the module's `tiny` fixture runs a whole reproduction
def test_eval_seeds_are_disjoint_from_the_data(tiny):
    ds = LeRobotDataset("local/raw", root=tiny / "raw")
    data_seeds = set(np.asarray(ds.hf_dataset.with_format("numpy")["seed"]).reshape(-1).tolist())
    assert len(data_seeds) == PRESETS["tiny"].episodes
    for path in (tiny / "eval").glob("*.json"):
        assert not data_seeds & set(json.loads(path.read_text())["seeds"]), path.name
    # the DT's checkpoint records its training seeds: evaluating on them is refused
    cfg = json.loads((tiny / "dt" / "config.json").read_text())
    assert set(cfg["train_seeds"]) == data_seeds


@pytest.mark.slow  # the module's `tiny` fixture runs a whole reproduction
def test_eval_refuses_training_seeds(tiny, capsys):
    # reproduce collected with --seed 0: eval seeds drawn from 0 are the dataset's own
    assert draw_seeds(0, 2)[0] in set(json.loads((tiny / "dt" / "config.json").read_text())["train_seeds"])
    rc = main(["eval", "--policy", str(tiny / "dt"), "--episodes", "2", "--seed", "0", "--max-steps", "20"])
    assert rc == 2
    assert "evaluation seed(s) are in the training data" in capsys.readouterr().err


@pytest.mark.slow  # the module's `tiny` fixture runs a whole reproduction
def test_eval_cli_writes_json_plot_and_video(tiny, tmp_path):
    out = tmp_path / "bc.json"
    rc = main(["eval", "--policy", str(tiny / "bc"), "--episodes", "2", "--max-steps", "25",
               "--out", str(out), "--video", str(tmp_path / "videos"), "--video-episodes", "1"])
    assert rc == 0
    res = json.loads(out.read_text())
    assert {"policy", "episodes", "returns", "mean", "std", "seeds"} <= set(res)
    assert res["episodes"] == 2 and res["lengths"] == [25, 25]
    assert res["std"] == pytest.approx(np.std(res["returns"]))
    assert out.with_suffix(".png").exists()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


@pytest.mark.slow  # the module's `tiny` fixture runs a whole reproduction
def test_rerun_skips_finished_stages(tiny, capsys):
    assert main(["reproduce", "--preset", "tiny", "--out", str(tiny)]) == 0
    printed = capsys.readouterr().out
    for stage in ("collect", "train-vae", "encode", "train-dt", "train-bc"):
        assert f"[reproduce] {stage}: done in an earlier run, skipped" in printed


def test_every_preset_is_bounded_by_steps_not_minutes():
    """The same command gives the same data: no stage stops on a clock (issue 10: PPO stopped after 8 minutes)."""
    for name, preset in PRESETS.items():
        assert "--time-limit-min" not in preset.policy_args, name
        if preset.train_policies and name != "paper":  # paper: the preset's own 4e6 timesteps
            assert "--timesteps" in preset.policy_args, name
    # the second mixture holds the best scripted driver beside the weaker ones
    best = PRESETS["cpu-best"].behaviour
    assert "pursuit:skill=1" in best and set(PRESETS["cpu"].behaviour) < set(best)


def test_threads_reach_the_ppo_stage_but_not_its_resume(tmp_path, monkeypatch, capsys):
    """--threads decides how PPO's sums round (so the data it collects): a fresh PPO stage gets it; a resumed one
    keeps its saved settings (train-policy refuses --threads with --resume)."""
    import ldt.benchmark.reproduce as reproduce

    argvs = []
    monkeypatch.setattr(reproduce, "run_stage", lambda stages, name, argv: argvs.append(argv))
    preset = PRESETS["cpu"]
    specs = reproduce.train_policies(None, preset, tmp_path, threads=3)
    assert specs == [f"ppo:{tmp_path / 'ppo-0'}"]
    assert argvs[0][argvs[0].index("--threads") + 1] == "3" and "--resume" not in argvs[0]
    (tmp_path / "ppo-0").mkdir()
    reproduce.train_policies(None, preset, tmp_path, threads=3)
    assert "--resume" in argvs[1] and "--threads" not in argvs[1]
    assert main(["train-policy", "ppo", "--out", str(tmp_path / "x"), "--resume", "--threads", "2"]) != 0
    assert "only --timesteps and --time-limit-min may be given (got --threads)" in capsys.readouterr().err


@pytest.mark.slow  # the module's `tiny` fixture runs a whole reproduction
def test_data_only_stops_after_the_latent_dataset(tiny, tmp_path):
    # on the finished tiny run every data stage is done: --data-only returns without training or evaluating
    import shutil

    copy = tmp_path / "tiny"
    shutil.copytree(tiny, copy, symlinks=True)
    shutil.rmtree(copy / "eval")
    (copy / "results.md").unlink()
    assert main(["reproduce", "--preset", "tiny", "--out", str(copy), "--data-only"]) == 0
    assert (copy / "latent" / "meta" / "info.json").exists()
    assert not (copy / "eval").exists() and not (copy / "results.md").exists()


@pytest.mark.slow
def test_precision_and_envs_per_worker_reach_the_eval_rows(tiny, tmp_path):
    # the pre-bf16, one-env-at-a-time run of the README's before/after timing: the finished tiny run's
    # evaluation redone with `--precision fp32 --envs-per-worker 1`, each row's time recorded
    import shutil

    copy = tmp_path / "tiny"
    shutil.copytree(tiny, copy, symlinks=True)
    shutil.rmtree(copy / "eval")
    assert main(["reproduce", "--preset", "tiny", "--out", str(copy), "--precision", "fp32",
                 "--envs-per-worker", "1"]) == 0
    dt = json.loads((copy / "eval" / "dt.json").read_text())
    assert dt["precision"] == "fp32" and dt["envs_per_worker"] == 1
    done = json.loads((copy / "reproduce.json").read_text())["done"]
    assert {f"eval:{m}" for m in PRESETS["tiny"].offline} <= set(done)
    assert all(done[f"eval:{m}"]["seconds"] > 0 for m in PRESETS["tiny"].offline)
    default = json.loads((tiny / "eval" / "dt.json").read_text())
    assert default["seeds"] == dt["seeds"]  # the same test episodes, only the compute differs


@pytest.mark.slow
def test_bench_reproduce_runs_before_and_after_side_by_side(tiny, tmp_path):
    # scripts/bench_reproduce.py on the tiny preset, its shared stages (PPO, collect) copied from the finished
    # tiny run: both variants finish, their times are reported, and the scripted drivers' rows (no torch in
    # them, the same test seeds) are identical before and after
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_reproduce.py"
    spec = importlib.util.spec_from_file_location("bench_reproduce", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "bench"
    result = bench.main(["--data", str(tiny), "--out", str(out), "--preset", "tiny"])
    for v in ("before", "after"):
        t = result["timing"][v]
        assert t["rc"] == 0 and t["wall_s"] > 0 and t["cpu_s"] > 0 and not t["resumed"]
        assert {"train-vae", "encode", "train-dt", "eval:dt"} <= set(result["stages"][v])
        # the shared stages were copied, not rerun
        assert result["stages"][v]["collect"] == json.loads((tiny / "reproduce.json").read_text())["done"]["collect"]
    assert json.loads((out / "before" / "eval" / "dt.json").read_text())["precision"] == "fp32"
    rows = result["rows"]
    for spec_ in PRESETS["tiny"].behaviour:
        assert rows["before"][spec_] == rows["after"][spec_], spec_
    assert set(rows["before"]) == set(rows["after"]) and len(rows["before"]) == 4 + len(PRESETS["tiny"].offline)
    text = (out / "bench_reproduce.md").read_text()
    assert "| train-vae |" in text and "**all (CPU, process tree)**" in text
    # a second run finds both finished and only reports
    again = bench.main(["--data", str(tiny), "--out", str(out), "--preset", "tiny"])
    assert again["timing"] == result["timing"]


def test_reproduce_refuses_bad_eval_settings_before_any_stage(tmp_path, capsys):
    # parse time, not after the training stages: nothing is created
    for flag, value, says in (("--envs-per-worker", "0", "must be >= 1"), ("--precision", "fp16", "invalid choice")):
        assert main(["reproduce", "--preset", "tiny", "--out", str(tmp_path / "r"), flag, value]) == 2
        assert says in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
