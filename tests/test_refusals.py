"""Issue 39: on the newer surfaces, every bad value is one line and exit 2 (or an honest, fast no-op), and no file
is rewritten on the way to the error: snapshots, validation.json, the estimate and its cost table, a study's
saved state, count flags."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from bad_inputs import tree_hash
from latent_data import pinned_latent

from ldt.cli.main import main
from ldt.training.snapshots import list_snapshots

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_with_snapshots(tmp_path_factory):
    base = tmp_path_factory.mktemp("refusals")
    lat = pinned_latent(base, [30, 30])
    run = base / "dt"
    # a billion snapshots of a 10-step run: clipped (with a note) to the 5 distinct ones, at once
    t0 = time.perf_counter()
    assert main(["train", "dt", "--dataset", str(lat), "--out", str(run), "--preset", "tiny", "--steps", "10",
                 "--snapshots", "1000000000"]) == 0
    return run, time.perf_counter() - t0


def test_snapshots_above_what_a_run_has_are_clipped_at_once(run_with_snapshots):
    run, seconds = run_with_snapshots
    assert [s for s, _ in list_snapshots(run)] == [1, 2, 3, 5, 10]
    assert seconds < 120  # the tiny training itself; the snapshot plan used to never finish


@pytest.mark.parametrize("content, field", [
    ("{not json", "not valid validation JSON"),
    ("[1, 2]", "expected a JSON object"),
    (None, "field 'scores' is not an object"),
    ("bad-score", "is not a step with a numeric 'mean'"),
])
def test_a_damaged_validation_json_is_one_line_and_left_as_it_is(run_with_snapshots, tmp_path, capsys, content,
                                                                 field):
    import shutil

    src, _ = run_with_snapshots
    run = tmp_path / "run"
    shutil.copytree(src, run)
    settings = {"episodes": 1, "seed": 2000003, "max_steps": 5, "renderer": "exact"}
    text = {None: json.dumps({"settings": settings, "scores": [3]}),
            "bad-score": json.dumps({"settings": settings, "scores": {"1": {"mean": "high"}}})}.get(content, content)
    (run / "validation.json").write_text(text)
    before = tree_hash(run)
    assert main(["select-checkpoint", "--policy", str(run), "--episodes", "1", "--max-steps", "5"]) == 2
    err = capsys.readouterr().err
    assert field in err and "validation.json" in err and err.count("\n") == 1, err
    assert tree_hash(run) == before


def test_estimate_never_runs_cells(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["benchmark", "--preset", "tiny", "--estimate", "--out", str(out)]) == 2
    assert "only a study has a CPU estimate" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("costs, field", [
    ("{", "not valid cost table JSON"),
    ('{"eval_cpu_s_per_step": {"dt-exact": 0.01, "dt-fast": 0.005}}', "field 'train_cpu_s_per_update' missing"),
    ('{"train_cpu_s_per_update": {"dt": "slow"}, "eval_cpu_s_per_step": {"dt-exact": 0.01, "dt-fast": 0.005}}',
     "'dt' is not a CPU-seconds number"),
    ('{"train_cpu_s_per_update": {}, "eval_cpu_s_per_step": {"dt-fast": 0.005}}', "no 'dt-exact' entry"),
])
def test_a_bad_cost_table_is_one_line(tmp_path, capsys, costs, field):
    path = tmp_path / "costs.json"
    path.write_text(costs)
    assert main(["benchmark", "--preset", "paper-data", "--estimate", "--costs", str(path), "--out",
                 str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert field in err and str(path) in err and err.count("\n") == 1, err


def test_restoring_a_study_state_refuses_a_missing_or_damaged_source(tmp_path):
    script = [sys.executable, str(REPO / "scripts" / "study_state.py"), "restore"]
    damaged = tmp_path / "saved"
    (damaged / "cells").mkdir(parents=True)
    (damaged / "benchmark.json").write_text('{"settings": {"preset": "paper-data"}}')
    (damaged / "cells" / "train_dt.json").write_text('{"cell": "train/dt"')  # cut short
    (tmp_path / "a-file").write_text("x")
    for src, says in ((tmp_path / "missing", "no such saved study state folder"),
                      (tmp_path / "a-file", "is a file"), (damaged, "not valid JSON")):
        res = subprocess.run([*script, str(src), str(tmp_path / "out")], capture_output=True, text=True)
        assert res.returncode == 2 and says in res.stderr and res.stderr.count("\n") == 1, res.stderr
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, flag", [
    (["probe", "--dataset", "x", "--max-episodes", "-1"], "--max-episodes"),
    (["probe", "--dataset", "x", "--seed", "-1"], "--seed"),
    (["relabel", "--dataset", "x", "--out", "y", "--threads", "-1"], "--threads"),
    (["relabel", "--dataset", "x", "--out", "y", "--seed", "-1"], "--seed"),
    (["reproduce", "--out", "y", "--workers", "0"], "--workers"),
    (["train", "dt", "--dataset", "x", "--out", "y", "--expectile", "1.5"], "--expectile"),
])
def test_count_flags_refuse_values_a_slice_or_range_would_reinterpret(argv, flag, capsys):
    assert main(argv) == 2
    assert f"argument {flag}:" in capsys.readouterr().err


def test_a_checkpoint_config_that_no_longer_fits_its_weights_is_one_line(tmp_path, capsys):
    from bad_inputs import edit_json

    lat = pinned_latent(tmp_path, [30, 30])
    ckpt = tmp_path / "iql"
    assert main(["train", "iql", "--dataset", str(lat), "--out", str(ckpt), "--preset", "tiny", "--steps", "2"]) == 0
    evaluate = ["eval", "--policy", str(ckpt), "--episodes", "1", "--max-steps", "3"]
    edit_json(ckpt / "config.json", lambda c: {**c, "context": 3})  # its networks were built for one latent
    capsys.readouterr()
    assert main(evaluate) == 2
    err = capsys.readouterr().err
    assert "do not fit model.safetensors" in err and "context 3" in err and err.count("\n") == 1, err
    edit_json(ckpt / "config.json", lambda c: {**c, "context": 1, "model_type": "dt"})
    assert main(evaluate) == 2
    err = capsys.readouterr().err
    assert "read as model_type 'dt'" in err and err.count("\n") == 1, err
