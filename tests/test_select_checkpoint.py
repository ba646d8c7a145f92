"""Log-spaced snapshots and `ldt select-checkpoint`: the curve, the choice, its seeds refused at test, resume."""

from __future__ import annotations

import json

import pytest
from latent_data import pinned_latent

from ldt.cli.main import main
from ldt.env.factory import draw_seeds
from ldt.data.contracts import folder_hash
from ldt.env.factory import DEFAULT_VAL_SEED
from ldt.training.snapshots import list_snapshots, snapshot_steps


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    """An untrained tiny VAE and a latent dataset pinned to it, so `ldt eval` can encode frames online."""
    return pinned_latent(tmp_path_factory.mktemp("snap"), [40, 30, 50, 25])


def test_snapshot_steps_are_log_spaced_and_end_at_the_run():
    assert snapshot_steps(8000, 4) == [1000, 2000, 4000, 8000]
    assert snapshot_steps(10, 3) == [3, 5, 10]
    assert snapshot_steps(2, 5) == [1, 2]          # distinct, at least 1
    assert snapshot_steps(100, 0) == []


@pytest.mark.slow
@pytest.mark.parametrize("model, flags", [("bc", []), ("iql", ["--context", "3"])])
def test_snapshots_are_scored_on_validation_seeds_and_the_best_is_kept(pinned, tmp_path, capsys, model, flags):
    run = tmp_path / model
    assert main(["train", model, "--dataset", str(pinned), "--out", str(run), "--preset", "tiny", "--steps", "8",
                 "--snapshots", "3", "--seed", "1", *flags]) == 0
    snaps = list_snapshots(run)
    assert [s for s, _ in snaps] == [2, 4, 8]
    for step, folder in snaps:  # each a whole checkpoint; the last one is the run's final weights
        assert (folder / "config.json").is_file() and not (folder / "training_state").exists()
    assert folder_hash(snaps[-1][1]) == folder_hash(run)
    assert folder_hash(snaps[0][1]) != folder_hash(run)  # other weights: not the same file copied three times

    argv = ["select-checkpoint", "--policy", str(run), "--episodes", "2", "--max-steps", "15"]
    assert main(argv) == 0
    curve = json.loads((run / "validation.json").read_text())
    assert curve["steps"] == [2, 4, 8] and len(curve["means"]) == 3
    assert curve["chosen_step"] == curve["steps"][max(range(3), key=lambda i: (curve["means"][i], -i))]
    assert curve["rising"] == (curve["chosen_step"] == 8)
    val = draw_seeds(DEFAULT_VAL_SEED, 2)
    assert curve["val_seeds"] == val
    for s in curve["steps"]:
        assert len(curve["scores"][str(s)]["returns"]) == 2
    selected = json.loads((run / "selected" / "config.json").read_text())
    assert selected["checkpoint_search"]["chosen_step"] == curve["chosen_step"]
    assert set(val) <= set(selected["val_seeds"])
    chosen = dict(snaps)[curve["chosen_step"]]
    assert (run / "selected" / "model.safetensors").read_bytes() == (chosen / "model.safetensors").read_bytes()
    if model == "iql":
        assert selected["context"] == 3

    # the test protocol never reads a validation seed: eval of the selected checkpoint on them is refused
    capsys.readouterr()
    assert main(["eval", "--policy", str(run / "selected"), "--episodes", "2", "--seed", str(DEFAULT_VAL_SEED),
                 "--max-steps", "5"]) != 0
    assert "validation seeds" in capsys.readouterr().err

    # a search killed after two snapshots resumes: the saved scores are kept, only the missing one is run
    partial = {"settings": curve["settings"], "scores": {k: curve["scores"][k] for k in ("2", "4")}}
    partial["scores"]["2"] = {**partial["scores"]["2"], "mean": 1e6}  # a marker: a rerun would overwrite it
    (run / "validation.json").write_text(json.dumps(partial))
    assert main(argv) == 0
    again = json.loads((run / "validation.json").read_text())
    assert again["means"][0] == 1e6 and again["chosen_step"] == 2 and again["means"][2] == curve["means"][2]


def test_select_checkpoint_without_snapshots_names_the_flag(pinned, tmp_path, capsys):
    run = tmp_path / "bc"
    assert main(["train", "bc", "--dataset", str(pinned), "--out", str(run), "--preset", "tiny", "--steps", "3"]) == 0
    assert main(["select-checkpoint", "--policy", str(run), "--episodes", "1"]) != 0
    assert "--snapshots" in capsys.readouterr().err
