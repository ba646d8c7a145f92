"""A study is a file (experiments/*/preset.toml): read back, it plans exactly the cells the code-defined presets
planned before the move (tests/study_plans.json, dumped from them), and a bad file is refused in one line that
names the file and the key."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from clirun import cli

from ldt.benchmark.study import EXPERIMENTS, data_cells, find_study, load_study, plan_study
from ldt.benchmark.study_run import _chunks
from ldt.core.errors import ConfigError, UsageError

# the dump's inputs: any fixed facts do, the plan is a pure function of them and the preset
FACTS = {"frames": 303_000, "seeds": list(range(303)), "best_return": 800.0, "behaviour": ["random", "pursuit"],
         "raw": "/data/raw"}
TEST_SEED = 777_000_001
OUT = Path("/OUT")
PLANS = json.loads((Path(__file__).parent / "study_plans.json").read_text())


def _cell(c) -> dict:
    return {"id": c.id, "argv": " ".join(c.argv), "deps": list(c.deps), "weight": str(c.weight),
            "output": None if c.output is None else str(c.output), "resume": c.resume_flag}


def _dump(study) -> dict:
    cells = plan_study(OUT, study, FACTS, OUT / "data" / "latent", TEST_SEED)
    index = {c.id: i for i, c in enumerate(cells)}
    return {"data": [_cell(c) for c in data_cells(OUT, study, 4)], "cells": [_cell(c) for c in cells],
            "chunks": [[index[c.id] for c in g] for g in _chunks(study, cells)]}


@pytest.mark.parametrize("name", sorted(PLANS))
def test_each_cell_runs_once_and_after_what_it_reads(name):
    study = load_study(EXPERIMENTS / name.replace("-", "_") / "preset.toml")
    cells = plan_study(OUT, study, FACTS, OUT / "data" / "latent", TEST_SEED)
    chunk_of = {c.id: i for i, g in enumerate(_chunks(study, cells)) for c in g}
    assert sorted(chunk_of) == sorted(c.id for c in cells) and sum(map(len, _chunks(study, cells))) == len(cells)
    for c in cells:
        assert all(chunk_of[d] <= chunk_of[c.id] for d in c.deps if d in chunk_of), c.id


@pytest.mark.parametrize("name", sorted(PLANS))
def test_each_study_file_plans_exactly_the_cells_its_code_did(name):
    path = EXPERIMENTS / name.replace("-", "_") / "preset.toml"
    study = load_study(path)
    assert study.name == name and find_study(name) == study == find_study(str(path))
    got, want = _dump(study), PLANS[name]
    assert [c["id"] for c in got["cells"]] == [c["id"] for c in want["cells"]]  # a readable first failure
    assert got == want


def test_every_study_under_experiments_has_its_readme_and_a_plan_on_record():
    found = sorted(p.parent.name.replace("_", "-") for p in EXPERIMENTS.glob("*/preset.toml"))
    assert found == sorted(PLANS)
    assert all((EXPERIMENTS / n.replace("-", "_") / "README.md").is_file() for n in found)


GOOD = 'name = "x"\ndata_preset = "tiny"\nepisodes = 8\ntrain_preset = "tiny"\ntrain_flags = []\nsnapshots = 2\n' \
       'val_episodes = 1\nval_renderer = "fast"\nselect_fractions = [0.5, 1]\ntest_episodes = 3\n' \
       'scaling_test_episodes = 2\n\n[[methods]]\nname = "dt"\nmodel = "dt"\nbatch_size = 16\nsteps = 6\nseeds = 1\n'


def test_a_minimal_file_takes_the_defaults_of_the_keys_it_leaves_out(tmp_path):
    (tmp_path / "s.toml").write_text(GOOD)
    study = load_study(tmp_path / "s.toml")
    assert study.select_fractions == (0.5, 1.0) and study.more_test_episodes == 0 and study.max_steps is None
    (m,) = study.methods
    assert m.sizes == () and m.flags == () and m.trainer == "ldt" and not m.conditioned


@pytest.mark.parametrize("text, says", [
    ('name = "x"\nepisodes 8\n', "not TOML (Expected '=' after a key in a key/value pair (at line 2, column 10))"),
    (GOOD.replace("snapshots = 2", "snapshot = 2"), "snapshot: unknown key (known: name, data_preset"),
    (GOOD + "step = 3\n", "methods[0] (dt).step: unknown key"),
    (GOOD.replace("steps = 6", 'steps = "6"'), "methods[0] (dt).steps: expected an integer, got '6'"),
    (GOOD.replace("seeds = 1", "seeds = true"), "methods[0] (dt).seeds: expected an integer, got True"),
    (GOOD.replace("steps = 6", "steps = 0"), "methods[0] (dt).steps: 0 is below 1"),
    (GOOD.replace("train_flags = []", 'train_flags = "--precision bf16"'), "train_flags: expected a list, got"),
    (GOOD.replace("[0.5, 1]", '[0.5, "1"]'), "select_fractions[1]: expected a number, got '1'"),
    (GOOD.replace('"fast"', '"fastest"'), "val_renderer: 'fastest' is not one of exact, fast"),
    (GOOD.replace("test_episodes = 3\n", ""), "test_episodes: missing"),
    (GOOD.replace("seeds = 1\n", ""), "methods[0] (dt).seeds: missing"),
    (GOOD.split("[[methods]]")[0], "methods: expected one or more [[methods]] tables"),
    (GOOD + "sizes = [4, 80]\n", "methods[0] (dt).sizes: [4, 80] exceed episodes = 8"),
    (GOOD + GOOD.split("\n\n")[1], "methods[1].name: 'dt' names two rows"),
    (GOOD.replace("\n\n", '\nversus = ["bc-10%"]\n\n'), "versus: 'bc-10%' is not a row of the study (dt)"),
])
def test_a_bad_study_file_is_one_error_naming_the_file_and_the_key(tmp_path, capsys, text, says):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="^" + re.escape(str(path)) + ": ") as err:
        load_study(path)
    assert says in str(err.value) and "\n" not in str(err.value)
    # through the verb: exit 2 and that one line, before anything is written to --out
    rc, line = cli(capsys, "benchmark", "--preset", path, "--out", tmp_path / "out")
    assert rc == 2 and line == f"ldt benchmark: error: {err.value}" and not (tmp_path / "out").exists()


def test_a_missing_file_or_unknown_name_is_one_line(tmp_path, capsys, monkeypatch):
    rc, line = cli(capsys, "benchmark", "--preset", tmp_path / "none.toml", "--out", tmp_path / "out")
    assert rc == 2 and line.endswith(f"--preset {tmp_path / 'none.toml'}: no such study file")
    rc, line = cli(capsys, "benchmark", "--preset", "paper-dta", "--out", tmp_path / "out")
    assert rc == 2 and "--preset paper-dta: not a table (tiny, cpu, cpu-best)" in line and "paper-data" in line
    assert not (tmp_path / "out").exists()
    # a study whose folder and name disagree would resume as another study: refused
    import ldt.benchmark.study

    (tmp_path / "my_study").mkdir()
    (tmp_path / "my_study" / "preset.toml").write_text(GOOD)
    monkeypatch.setattr(ldt.benchmark.study, "EXPERIMENTS", tmp_path)
    with pytest.raises(ConfigError, match="name: 'x', but its folder names it 'my-study'"):
        find_study("my-study")
    monkeypatch.setattr(ldt.benchmark.study, "EXPERIMENTS", tmp_path / "installed")  # no experiments/ at all
    with pytest.raises(UsageError, match="a study name \\(source checkout only\\)"):
        find_study("paper-data")


def test_a_seed_of_four_full_size_rows_shares_a_chunk_so_the_short_chains_fill_the_core_the_long_one_holds():
    study = load_study(EXPERIMENTS / "paper_claim" / "preset.toml")
    cells = plan_study(OUT, study, FACTS, OUT / "data" / "latent", TEST_SEED)

    def trains(workers):
        return [sorted(c.id for c in g if c.id.startswith("train/")) for g in _chunks(study, cells, workers)[1:]]

    assert trains(2)[0] == sorted(f"train/{m}/e303/seed0" for m in ("dt", "bc", "dt-10%", "bc-10%"))
    assert len(trains(2)) == 5 and all(len(t) == 4 for t in trains(2))  # a seed a chunk, its four rows' chains
    assert trains(1)[0] == ["train/bc/e303/seed0", "train/dt/e303/seed0"] and len(trains(1)) == 10


def test_a_seed_whose_rows_all_wait_on_one_dreamer_shares_its_chunk_with_the_next_seed():
    study = load_study(EXPERIMENTS / "imagination" / "preset.toml")
    cells = plan_study(OUT, study, FACTS, OUT / "data" / "latent", TEST_SEED)
    chunks = _chunks(study, cells, workers=2)[1:]
    seeds = [sorted({c.id.rsplit("/seed", 1)[1].split("/")[0] for c in g if c.id.startswith("train/")})
             for g in chunks]
    # seed s's three imagined rows learn from bc-10% seed s's dreams: one set of chains a seed, so two seeds a chunk
    assert seeds == [["0", "1"], ["2", "3"], ["4"]], seeds
    assert sum(c.id.startswith("imagine/") for c in chunks[0]) == 6  # both seeds' dreams, after their dreamers
    assert len(_chunks(study, cells, workers=1)) == 1 + 2 * 5  # one core: two rows of one seed a chunk
