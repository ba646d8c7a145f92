"""Issue 38 (imagination in a study): a study's imagined-data rows plan one world model, dreams from a real row's
chosen checkpoint, and rows that learn from both, and they run, resume and report like every other row."""

from __future__ import annotations

import json
import shutil

import pytest
from latent_data import pinned_latent

from ldt.benchmark.study import cell_estimates, estimate, load_study, plan_study
from ldt.benchmark.study_run import _chunks
from ldt.cli.main import build_verb_parser, main
from ldt.core.errors import ConfigError

TINY = """
name = "tiny-imagination"
data_preset = "tiny"
episodes = 8
train_preset = "tiny"
train_flags = []
snapshots = 2
val_episodes = 1
val_renderer = "fast"
select_fractions = [1.0]
test_episodes = 2
scaling_test_episodes = 2
max_steps = 30
curve_test_episodes = 1
world_model_flags = ["--preset", "tiny", "--steps", "60", "--hidden-size", "32", "--horizon", "3"]

[[imaginations]]
name = "top"
policy = "bc-top"
flags = ["--top-percent", "50", "--segments", "6", "--horizon", "8", "--keep-all"]  # (a tiny model's dreams)

[[methods]]
name = "bc-top"
model = "bc"
flags = ["--top-percent", "50"]
batch_size = 16
steps = 6
seeds = 1
curve_tests = true

[[methods]]
name = "bc-top+img"
model = "bc"
flags = ["--top-percent", "50"]
imagined = "top"
imagined_fraction = 0.5
batch_size = 16
steps = 6
seeds = 1
"""
FACTS = {"frames": 300, "seeds": list(range(8)), "best_return": 50.0, "behaviour": ["random"]}


def _study(tmp_path, text=TINY):
    path = tmp_path / "preset.toml"
    path.write_text(text)
    return load_study(path)


def test_the_plan_trains_one_world_model_dreams_with_the_real_row_then_trains_the_imagined_one(tmp_path):
    study = _study(tmp_path)
    out, latent = tmp_path / "out", tmp_path / "latent"
    cells = {c.id: c for c in plan_study(out, study, FACTS, latent, 123)}
    world, dream, train = cells["world"], cells["imagine/top"], cells["train/bc-top+img/e8/seed0"]
    assert world.argv[:5] == ["train-world-model", "--dataset", str(latent), "--out", str(out / "world")]
    assert world.resume_flag and "--steps" in world.argv
    # the dreams wait for the world model and for the real row's seed 0 to choose its checkpoint
    assert dream.deps == ("world", "select/bc-top/e8/seed0")
    assert dream.argv[dream.argv.index("--policy") + 1] == str(out / "runs" / "e8" / "bc-top" / "seed0" / "selected")
    assert dream.argv[dream.argv.index("--out") + 1] == str(out / "imagined" / "top")
    assert train.argv[-4:] == ["--imagined", str(out / "imagined" / "top"), "--imagined-fraction", "0.5"]
    assert train.deps == ("imagine/top",) and "--imagined" not in cells["train/bc-top/e8/seed0"].argv
    for cell in cells.values():  # every planned command parses as the verb's own flags
        parser, _ = build_verb_parser(cell.argv[0])
        parser.parse_args(cell.argv[1:])
    prep, *chains = _chunks(study, list(cells.values()))
    assert "world" in [c.id for c in prep]
    assert [c.id for c in chains[0]].count("imagine/top") == 1  # with the rows it feeds, after its dreamer's select


def test_per_seed_dreams_give_each_training_seed_the_dreams_of_its_own_dreamer_seed(tmp_path):
    text = TINY.replace('"--keep-all"]', '"--keep-all"]\nper_seed = true').replace("seeds = 1", "seeds = 2")
    study = _study(tmp_path, text)
    out = tmp_path / "out"
    cells = {c.id: c for c in plan_study(out, study, FACTS, tmp_path / "latent", 123)}
    assert "imagine/top" not in cells
    for seed in (0, 1):
        dream = cells[f"imagine/top/seed{seed}"]
        assert dream.deps == ("world", f"select/bc-top/e8/seed{seed}")
        assert dream.argv[dream.argv.index("--seed") + 1] == str(seed)
        assert dream.argv[dream.argv.index("--policy") + 1].endswith(f"bc-top/seed{seed}/selected")
        train = cells[f"train/bc-top+img/e8/seed{seed}"]
        assert train.deps == (f"imagine/top/seed{seed}",)
        assert train.argv[train.argv.index("--imagined") + 1] == str(out / "imagined" / "top" / f"seed{seed}")
    with pytest.raises(ConfigError, match="its per-seed dreams come from bc-top's 2 training seeds"):
        _study(tmp_path, text.replace("imagined_fraction = 0.5\nbatch_size = 16\nsteps = 6\nseeds = 2",
                                      "imagined_fraction = 0.5\nbatch_size = 16\nsteps = 6\nseeds = 3"))


def test_the_estimate_counts_the_world_model_and_the_dreams(tmp_path):
    study = _study(tmp_path)
    costs = {"train_cpu_s_per_update": {"bc": 0.1}, "eval_cpu_s_per_step": {"dt-exact": 0.01, "dt-fast": 0.005},
             "world_cpu_s_per_step": 0.2, "imagine_cpu_s_per_segment": 0.5}
    cells = cell_estimates(study, costs)
    assert cells["world"] == pytest.approx(60 * 0.2) and cells["imagine/top"] == pytest.approx(6 * 0.5)
    parts = estimate(study, costs, behaviour=0)["cpu_s"]
    assert parts["world model"] == 12 and parts["dreams"] == 3
    # the snapshot tests are costed under the ids their cells have; no --steps: the world preset's own
    assert cells["curve/bc-top/e8/seed0/step3"] == cells["curve/bc-top/e8/seed0/step6"] == pytest.approx(1 * 30 * 0.01)
    from ldt.models.world.configuration_world import PRESETS

    default = _study(tmp_path, TINY.replace('"--steps", "60", ', ""))
    assert cell_estimates(default, costs)["world"] == pytest.approx(PRESETS["tiny"]["steps"] * 0.2)


@pytest.mark.parametrize("change, error", [
    (('imagined = "top"', 'imagined = "nope"'), "'nope' is not an imagination"),
    (("imagined_fraction = 0.5", "imagined_fraction = 0.75"), "at most half a batch"),
    (('policy = "bc-top"', 'policy = "bc-top+img"'), "trained on real data"),
    (('policy = "bc-top"', 'policy = "dt"'), "'dt' is not a row"),
    (('name = "top"', 'name = "a/b"'), r"imaginations\[0\] \(a/b\).name: 'a/b' names a folder"),
    (('imagined = "top"\n', ""), r"imaginations\[0\] \(top\): no row learns from it"),
    (('name = "bc-top+img"\nmodel = "bc"', 'name = "bc-top+img"\nmodel = "iql"'), "iql trains with its own sampler"),
    (("seeds = 1\ncurve_tests = true", "seeds = 1\ncurve_tests = true\nside = true"), "is a side question"),
])
def test_a_bad_imagination_is_refused_naming_the_key(tmp_path, change, error):
    with pytest.raises(ConfigError, match=error):
        _study(tmp_path, TINY.replace(*change))


def test_an_imagined_row_listed_before_its_dreamer_is_refused(tmp_path):
    first, second = TINY.split("[[methods]]")[1:]
    with pytest.raises(ConfigError, match="must be listed before it"):
        _study(tmp_path, TINY.split("[[methods]]")[0] + "[[methods]]" + second + "[[methods]]" + first)


@pytest.mark.slow
def test_a_study_with_imagined_rows_runs_reports_and_redoes_nothing(tmp_path, capsys):
    latent = pinned_latent(tmp_path / "data", [40, 30, 50, 25, 35, 45, 30, 40])
    (tmp_path / "preset.toml").write_text(TINY)
    out = tmp_path / "study"
    argv = ["benchmark", "--preset", str(tmp_path / "preset.toml"), "--dataset", str(latent), "--out", str(out),
            "--workers", "2"]
    assert main(argv) == 0
    meta = json.loads((out / "imagined" / "top" / "meta" / "ldt.json").read_text())["imagined"]
    assert meta["tried"] == meta["kept"] == 6 and meta["top_percent"] == 50.0 and meta["filter"] is False
    assert meta["policies"] == [str(out / "runs" / "e8" / "bc-top" / "seed0" / "selected")]
    trained = json.loads((out / "runs" / "e8" / "bc-top+img" / "seed0" / "config.json").read_text())["dataset"]
    assert trained["imagined"]["fraction"] == 0.5 and trained["imagined"]["repo_id"] == str(out / "imagined" / "top")
    assert "imagined" not in json.loads((out / "runs" / "e8" / "bc-top" / "seed0" / "config.json").read_text())["dataset"]
    ev = json.loads((out / "eval" / "e8" / "bc-top+img" / "seed0.json").read_text())
    assert ev["episodes"] == 2
    results = (out / "results.md").read_text()
    assert "| bc-top+img |" in results and "## Imagined data" in results
    assert "| top | bc-top seed 0 | `--top-percent 50 --segments 6 --horizon 8 --keep-all` | 6 / 6 |" in results
    assert "| world | 1 |" in results and "| imagine | 1 |" in results  # their CPU, each a stage of its own
    records = {p.stem: json.loads(p.read_text()) for p in (out / "cells").glob("*.json")}
    assert records["world"]["cpu_seconds"] > 0 and records["imagine__top"]["cpu_seconds"] > 0

    # the dream as a judge of the real row's snapshots (scripts/dream_vs_real.py), in the study's own world model
    from clirun import load_script

    summary = tmp_path / "dream_vs_real.json"
    assert load_script("dream_vs_real").main([str(out), "--preset", str(tmp_path / "preset.toml"), "--world-model",
                                              str(out / "world"), "--episodes", "2", "--out-json", str(summary)]) == 0
    res = json.loads(summary.read_text())
    (run,) = res["runs"]
    assert run["name"] == "bc-top/seed0" and run["steps"] == [3, 6] and len(run["dream"]) == 2
    curve = [json.loads((out / "eval-curve" / "e8" / "bc-top" / "seed0" / f"step{s}.json").read_text())["returns"]
             for s in (3, 6)]
    assert run["test"] == [sum(c) / len(c) for c in curve]
    assert res["summary"]["snapshots"] == 2 and res["summary"]["cpu_s_per_dream_episode"] > 0
    assert set(res["summary"]["regret"]) == {"dream", "dream-expected", "validation"}  # (1 validation episode: no
    assert len(run["dream_expected"]) == 2                                            # 4-episode choice)

    shutil.rmtree(out / "logs")  # the same command again: nothing reruns
    capsys.readouterr()
    assert main(argv) == 0
    assert not list(out.glob("logs/*.log")) and (out / "results.md").read_text() == results
    assert (out / "world_hash.json").is_file()

    # the next machine session (scripts/study_state.py: results only, no weights, no imagined data). Every chain
    # finished: nothing reruns, not the world model nor the dreams
    state = load_script("study_state")
    assert state.save(out, tmp_path / "state") == 0
    assert (tmp_path / "state" / "world_hash.json").is_file()
    assert (tmp_path / "state" / "imagined" / "top" / "meta" / "ldt.json").is_file()
    assert list((tmp_path / "state" / "eval-curve").rglob("step*.json"))  # the snapshot tests travel too
    fresh = tmp_path / "fresh"
    assert state.restore(tmp_path / "state", fresh) == 0
    assert main([*argv[:-4], "--out", str(fresh), "--workers", "2"]) == 0
    assert not list(fresh.glob("logs/*.log"))
    assert (fresh / "results.md").read_text().split("## CPU time")[0] == results.split("## CPU time")[0]

    # the imagined row's test as if it had not run when the state was saved: on restore its chain reruns whole, and
    # so do the world model and the dreams it learns from, and the dreaming row's chain (its weights did not travel,
    # its test stays recorded); the world model is the pinned one (the same machine trains it bit for bit)
    from ldt.benchmark.cells import Ledger

    for p in (Ledger(out).path("eval/bc-top+img/e8/seed0"), out / "eval" / "e8" / "bc-top+img" / "seed0.json"):
        p.unlink()
    shutil.rmtree(tmp_path / "state")
    assert state.save(out, tmp_path / "state") == 0
    again = tmp_path / "again"
    assert state.restore(tmp_path / "state", again) == 0
    capsys.readouterr()
    assert main([*argv[:-4], "--out", str(again), "--workers", "2"]) == 0
    ran = sorted(p.stem for p in again.glob("logs/*.log"))
    assert ran == ["eval__bc-top_img__e8__seed0", "imagine__top", "select__bc-top__e8__seed0",
                   "select__bc-top_img__e8__seed0", "train__bc-top__e8__seed0", "train__bc-top_img__e8__seed0",
                   "world"], ran
    assert json.loads((again / "eval" / "e8" / "bc-top+img" / "seed0.json").read_text())["returns"] == ev["returns"]


TINY_MOPO = TINY.split("[[imaginations]]")[0] + """
[[methods]]
name = "td3bc"
model = "td3bc"
batch_size = 16
steps = 6
seeds = 1

[[methods]]
name = "mopo"
model = "mopo"
flags = ["--base", "td3bc"]
batch_size = 16
steps = 6
seeds = 1
"""


def test_a_mopo_row_plans_the_studys_world_model_and_waits_for_it(tmp_path):
    """A study without imaginations still trains its world model when a row is mopo; the mopo row's training
    waits for it and rolls out in it (`--world-model OUT/world`)."""
    study = _study(tmp_path, TINY_MOPO)
    cells = {c.id: c for c in plan_study(tmp_path / "out", study, FACTS, test_seed=7, latent=tmp_path / "lat")}
    train = cells["train/mopo/e8/seed0"]
    assert "world" in cells and "world" in train.deps and "world" not in cells["train/td3bc/e8/seed0"].deps
    argv = train.argv
    assert argv[argv.index("--world-model") + 1] == str(tmp_path / "out" / "world")
    assert "--world-model" not in cells["train/td3bc/e8/seed0"].argv
    costs = {"train_cpu_s_per_update": {"td3bc": 0.1}, "eval_cpu_s_per_step": {"dt-exact": 0.01, "dt-fast": 0.005},
             "world_cpu_s_per_step": 0.2}
    assert estimate(study, costs, behaviour=0)["cpu_s"]["world model"] == 12  # 60 steps x 0.2
    with pytest.raises(ConfigError, match="a mopo row learns in the study's world model"):
        _study(tmp_path, TINY_MOPO.replace('name = "mopo"\nmodel = "mopo"',
                                           'name = "mopo"\nmodel = "mopo"\nsizes = [4, 8]'))


@pytest.mark.slow
def test_a_study_with_a_mopo_row_runs_and_reports_it(tmp_path):
    latent = pinned_latent(tmp_path / "data", [40, 30, 50, 25, 35, 45, 30, 40])
    (tmp_path / "preset.toml").write_text(TINY_MOPO)
    out = tmp_path / "study"
    assert main(["benchmark", "--preset", str(tmp_path / "preset.toml"), "--dataset", str(latent), "--out", str(out),
                 "--workers", "2"]) == 0
    config = json.loads((out / "runs" / "e8" / "mopo" / "seed0" / "config.json").read_text())
    assert config["model_type"] == "mopo" and config["base"] == "td3bc"
    assert config["world_model"]["repo_id"] == str((out / "world").resolve())
    assert json.loads((out / "eval" / "e8" / "mopo" / "seed0.json").read_text())["episodes"] == 2
    results = (out / "results.md").read_text()
    assert "| mopo |" in results and "mopo learn in its dream (mopo)" in results
    assert "## Imagined data" not in results
