"""`ldt benchmark` and `ldt.benchmark.statistics`: known statistics, a tiny table that survives `kill -9` and comes out identical."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from latent_data import write_latent_dataset

from ldt.benchmark.presets import METHODS, PRESETS, method_steps

from ldt.benchmark.data import check_test_seeds

from ldt.benchmark.plan import plan
from ldt.cli.main import main
from ldt.data.contracts import folder_hash
from ldt.core.errors import UsageError
from ldt.benchmark.statistics import iqm, iqm_ci, summarise


# ---- statistics on known inputs -------------------------------------------------------------------
def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)              # mean of 3, 4, 5, 6
    assert iqm([0, 10, 10, 10, 10, 20, 1000, -1000]) == pytest.approx(10.0)  # middle half: 10, 10, 10, 10
    assert iqm([7.0]) == 7.0


def test_summary_statistics_of_known_returns():
    per_seed = [[1, 2, 3, 4, 100], [2, 3, 4, 5, 6], [0, 1, 2, 3, 4]]
    s = summarise(per_seed)
    pooled = np.array(per_seed, float).reshape(-1)
    assert (s.episodes, s.seeds) == (15, 3)
    assert s.mean == pytest.approx(pooled.mean()) and s.std == pytest.approx(pooled.std())
    assert s.seed_means == pytest.approx((22.0, 4.0, 2.0))
    assert s.seed_std == pytest.approx(np.std([22.0, 4.0, 2.0], ddof=1))
    assert s.iqm == pytest.approx(3.0)                              # trim 3 of 15 each side
    lo, hi = s.iqm_ci
    assert lo <= s.iqm <= hi and lo < hi
    assert summarise(per_seed).iqm_ci == s.iqm_ci                    # the bootstrap is seeded
    assert summarise([[5.0, 5.0, 5.0]]).seed_std is None             # one seed: no seed spread


def test_bootstrap_ci_covers_the_true_iqm_and_narrows_with_more_episodes():
    rng = np.random.default_rng(0)
    # IQM of N(100, 20^2) is 100 by symmetry
    small = iqm_ci(rng.normal(100, 20, size=(3, 20)).tolist(), reps=500)
    large = iqm_ci(rng.normal(100, 20, size=(3, 400)).tolist(), reps=500)
    assert small[0] < 100 < small[1] and large[0] < 100 < large[1]
    assert (large[1] - large[0]) < 0.5 * (small[1] - small[0])
    with pytest.raises(ValueError, match="same number of test episodes"):
        summarise([[1, 2], [1, 2, 3]])


# ---- protocol ------------------------------------------------------------------------------------
def test_every_method_gets_the_same_sample_budget():
    preset = PRESETS["cpu"]
    frames = 60_000
    samples = {m.name: method_steps(m, preset, frames) * m.batch_size for m in METHODS.values()}
    for name, n in samples.items():
        assert preset.epochs * frames <= n < preset.epochs * frames + METHODS[name].batch_size, name
    assert PRESETS["cpu"].seeds >= 3 and PRESETS["cpu"].eval_episodes == 20
    for want in ("dt", "bc", "bc-10%", "iql", "cql", "td3bc", "reinformer", "dt-qdt"):
        assert want in PRESETS["cpu"].methods and want in PRESETS["cpu-best"].methods


def test_return_conditioned_rows_choose_their_target_on_validation_seeds_before_the_test(tmp_path):
    preset = PRESETS["cpu"]
    facts = {"frames": 60_000, "best_return": 800.0, "behaviour": ["random"], "seeds": [1, 2]}
    cells = {c.id: c for c in plan(tmp_path, preset, [METHODS["dt"], METHODS["bc"]], facts, tmp_path / "lat", 7)}
    select = cells["select/dt/seed1"]
    assert select.deps == ("train/dt/seed1",) and cells["eval/dt/seed1"].deps == ("select/dt/seed1",)
    # the trained checkpoint, then the candidates: fractions of the data's best return
    ckpt = cells["train/dt/seed1"].argv[cells["train/dt/seed1"].argv.index("--out") + 1]
    assert select.argv == ["select-target", "--policy", ckpt, "--candidates", "640,800,960,1120",
                           "--episodes", str(preset.val_episodes)]
    assert "select/bc/seed1" not in cells and cells["eval/bc/seed1"].deps == ("train/bc/seed1",)


def test_validation_renderer_draws_only_the_target_search(tmp_path):
    facts = {"frames": 60_000, "best_return": 800.0, "behaviour": ["random"], "seeds": [1, 2]}
    cells = plan(tmp_path, PRESETS["cpu"], [METHODS["dt"]], facts, tmp_path / "lat", 7, val_renderer="fast")
    for c in cells:
        renderer = c.argv[c.argv.index("--renderer") + 1] if "--renderer" in c.argv else "exact"
        assert renderer == ("fast" if c.id.startswith("select/") else "exact"), c.id
    assert sum(c.id.startswith("select/") for c in cells) == PRESETS["cpu"].seeds


def test_results_list_each_seeds_target_search(tmp_path):
    from ldt.benchmark.report import _selection_lines

    for seed, chosen in ((0, 960.0), (1, 800.0)):
        run = tmp_path / "runs" / "dt" / f"seed{seed}"
        run.mkdir(parents=True)
        search = {"candidates": [640.0, 800.0, 960.0], "means": [500.0, 610.5, 640.25 - seed * 100], "episodes": 5}
        (run / "config.json").write_text(json.dumps({"target_return": chosen, "target_search": search}))
    lines = _selection_lines(tmp_path, [METHODS["dt"], METHODS["bc"]], seeds=2)
    assert lines[-2:] == ["| dt | 0 | 640: 500.0, 800: 610.5, 960: 640.2 | 960 |",
                          "| dt | 1 | 640: 500.0, 800: 610.5, 960: 540.2 | 800 |"]
    assert "5 episodes per candidate" in lines[1]


def test_test_seeds_that_overlap_data_or_validation_seeds_are_refused():
    check_test_seeds([1, 2], [3, 4], [5, 6])
    with pytest.raises(UsageError, match="dataset's episodes"):
        check_test_seeds([1, 2], [2, 3], [5])
    with pytest.raises(UsageError, match="validation seeds"):
        check_test_seeds([1, 2], [3], [1])
    # a second draw of test seeds: none may be a first-draw test seed either
    with pytest.raises(UsageError, match=r"1 second-draw test seed\(s\) are also the first draw of test seeds"):
        check_test_seeds([1, 2], [3], [5], first=[2, 7], name="second-draw test")


# ---- the command ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def latent(tmp_path_factory):
    from ldt.models.vae import VAEGAN, preset_config

    base = tmp_path_factory.mktemp("bench")
    torch.manual_seed(0)
    VAEGAN(preset_config("tiny")).save_pretrained(base / "vae")
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    return write_latent_dataset(base / "lat", [40, 30, 50, 25], dim=256, encoder=encoder)


def _argv(latent, out):
    return ["benchmark", "--preset", "tiny", "--dataset", str(latent), "--out", str(out), "--methods", "bc-mlp",
            "--seeds", "2", "--workers", "2"]


def _table(out) -> list[str]:
    """The results table: the first block of `|` lines of results.md."""
    lines = (out / "results.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return lines[start:end]


@pytest.mark.slow
def test_benchmark_survives_kill_9_resumes_without_redoing_cells_and_gives_the_identical_table(
        latent, tmp_path, capsys):
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(_argv(latent, first)) == 0
    table = _table(first)
    assert table[0].startswith("| method | kind | seeds × episodes | return mean ± std | std of seed means | IQM")
    rows = {line.split("|")[1].strip(): line for line in table[2:]}
    assert set(rows) == {"random", "bc-mlp"} and "| 2 × 2 |" in rows["bc-mlp"] and "| 1 × 2 |" in rows["random"]
    # each row holds its eval files' numbers: mean ± std pooled over the seeds' episodes, and each seed's mean
    per_seed = [json.loads((first / "eval" / "bc-mlp" / f"seed{s}.json").read_text())["returns"] for s in range(2)]
    pooled = np.concatenate(per_seed)
    assert f"| {pooled.mean():.1f} ± {pooled.std():.1f} |" in rows["bc-mlp"]
    assert f"| {np.mean(per_seed[0]):.0f}, {np.mean(per_seed[1]):.0f} |" in rows["bc-mlp"]
    behaviour = json.loads(next((first / "eval" / "behaviour").glob("*.json")).read_text())["returns"]
    assert f"| {np.mean(behaviour):.1f} ± {np.std(behaviour):.1f} |" in rows["random"]
    # the same test seeds for every row, behaviour included
    seeds = {json.dumps(json.loads(p.read_text())["seeds"]) for p in (first / "eval").rglob("*.json")}
    assert len(seeds) == 1
    assert (first / "returns_box.png").stat().st_size > 1000
    assert "Wall time:" in (first / "results.md").read_text()

    # the same command, killed (the whole process group) once a cell has finished, then run again
    proc = subprocess.Popen([sys.executable, "-m", "ldt", *_argv(latent, second)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "HF_HUB_OFFLINE": "1"})
    deadline = time.time() + 300
    while time.time() < deadline and not list((second / "cells").glob("*.json")):
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in (second / "cells").glob("*.json")}
    assert finished and len(finished) < len(list((first / "cells").glob("*.json")))
    capsys.readouterr()
    assert main(_argv(latent, second)) == 0
    printed = capsys.readouterr().out
    assert printed.count("done in an earlier run, skipped") == len(finished)
    for name, mtime in finished.items():  # not redone: its record was not rewritten
        assert (second / "cells" / name).stat().st_mtime_ns == mtime
    assert _table(second) == table  # deterministic: the same command gives the same table
    assert len(list((second / "cells").glob("*.json"))) == len(list((first / "cells").glob("*.json")))

    # the same folder with other settings is refused in one line
    assert main([*_argv(latent, second)[:-4], "--seeds", "3", "--workers", "2"]) == 2


def test_help_names_every_method(capsys):
    assert main(["benchmark", "--help"]) == 0  # a '%' in a help string would crash argparse's formatter
    text = capsys.readouterr().out
    assert all(name in text for name in ("bc-10%", "iql", "cql", "td3bc", "d3rlpy-dt", "dt-qdt", "reinformer"))
