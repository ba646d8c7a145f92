"""Issue 36: a checkpoint trained from relative paths travels.

A local input is recorded by its absolute path (and `local: true`); a reader looks for a moved one beside the
checkpoint (a project folder copied whole), checks its content hash either way, and otherwise says which recorded
folder is missing and that --encoder overrides it. A mistyped local path is told apart from an uncached Hub id."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ldt.cli.main import main

LEGACY = Path(__file__).parent / "fixtures" / "legacy"


def _project(root: Path, monkeypatch) -> Path:
    """`mine/raw` and `mine/vae` (copies of the small legacy artefacts), then encode and train with relative paths."""
    (root / "mine").mkdir(parents=True)
    for name in ("raw", "vae"):
        shutil.copytree(LEGACY / name, root / "mine" / name)
    monkeypatch.chdir(root)
    assert main(["encode", "--dataset", "mine/raw", "--vae", "mine/vae", "--out", "mine/latent"]) == 0
    assert main(["train", "dt", "--dataset", "mine/latent", "--out", "mine/dt", "--preset", "tiny", "--steps", "2",
                 "--hidden-size", "16", "--n-layer", "1"]) == 0
    return root / "mine"


def _eval(policy: Path, out: Path, *extra: str) -> int:
    return main(["eval", "--policy", str(policy), "--episodes", "1", "--max-steps", "8", "--out", str(out), *extra])


def test_a_checkpoint_trained_from_relative_paths_evaluates_from_another_folder(tmp_path, monkeypatch, capsys):
    mine = _project(tmp_path / "proj", monkeypatch)
    encoder = json.loads((mine / "dt" / "config.json").read_text())["encoder"]
    assert encoder["repo_id"] == str((mine / "vae").resolve()) and encoder["local"] is True
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert _eval(mine / "dt", tmp_path / "a.json") == 0, capsys.readouterr().err

    # the whole project copied elsewhere, the original gone: the encoder is found beside the checkpoint
    moved = tmp_path / "moved"
    shutil.move(str(tmp_path / "proj"), moved)
    assert _eval(moved / "mine" / "dt", tmp_path / "b.json") == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "a.json").read_text())["returns"] == json.loads(
        (tmp_path / "b.json").read_text())["returns"]

    # no encoder anywhere: one line naming the recorded folder and the flag that overrides it
    shutil.move(str(moved / "mine" / "vae"), tmp_path / "vae-kept")
    capsys.readouterr()
    assert _eval(moved / "mine" / "dt", tmp_path / "c.json") == 2
    err = capsys.readouterr().err
    assert f"recorded encoder, local folder {encoder['repo_id']}, is not there" in err and "--encoder" in err, err
    assert err.count("\n") == 1
    assert _eval(moved / "mine" / "dt", tmp_path / "c.json", "--encoder", str(tmp_path / "vae-kept")) == 0


def test_a_mistyped_local_path_is_not_sent_to_the_hub(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert main(["eval", "--policy", "mine/nonexist", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert f"no local folder {tmp_path / 'mine' / 'nonexist'}" in err and "not in the local Hub cache" in err, err


def test_a_world_model_trained_from_a_relative_path_dreams_and_imagines_from_another_folder(tmp_path, monkeypatch,
                                                                                            capsys):
    mine = _project(tmp_path / "proj", monkeypatch)  # (cwd: proj; the dt trained on `mine/latent`)
    assert main(["train-world-model", "--dataset", "mine/latent", "--out", "mine/wm", "--preset", "tiny", "--steps",
                 "20", "--hidden-size", "16", "--threads", "1"]) == 0
    latent = str((mine / "latent").resolve())
    for run in ("dt", "wm"):  # the training data by its absolute path, never `mine/latent` (which reads as a Hub id)
        assert json.loads((mine / run / "config.json").read_text())["dataset"] == {
            "repo_id": latent, "revision": None, "local": True}, run
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # `ldt imagine` re-reads the world model's dataset by its recorded path
    assert main(["imagine", "--world-model", str(mine / "wm"), "--policy", str(mine / "dt"), "--segments", "2",
                 "--horizon", "3", "--keep-all", "--out", "img"]) == 0, capsys.readouterr().err
    meta = json.loads((elsewhere / "img" / "meta" / "ldt.json").read_text())
    assert meta["source"]["repo_id"] == latent and meta["imagined"]["tried"] == 2
    assert main(["train", "bc", "--dataset", latent, "--imagined", "img", "--out", "bc", "--preset", "tiny",
                 "--steps", "2", "--hidden-size", "16", "--n-layer", "1"]) == 0
    imagined = json.loads((elsewhere / "bc" / "config.json").read_text())["dataset"]["imagined"]
    assert imagined["repo_id"] == str((elsewhere / "img").resolve()) and imagined["local"] is True
