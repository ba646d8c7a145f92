"""Issue 35: datasets and checkpoints written before the move into subpackages still load, evaluate and resume.

The artefacts in tests/fixtures/legacy/ were made by the older code (its README gives the commands); each test
works on a copy, so the fixtures stay as they were written.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ldt.cli.main import main
from ldt.data.windows import LatentEpisodes
from ldt.env.factory import Renderer, renderer_of_meta

LEGACY = Path(__file__).parent / "fixtures" / "legacy"


@pytest.fixture
def legacy(tmp_path) -> Path:
    root = tmp_path / "legacy"
    shutil.copytree(LEGACY, root)
    return root


def test_old_metadata_reads_with_its_renderer(legacy):
    for name in ("raw", "latent"):
        meta = json.loads((legacy / name / "meta" / "ldt.json").read_text())
        assert meta["fast_env"] is True  # written by the older code
        assert renderer_of_meta(meta) is Renderer.EXACT
    episodes = LatentEpisodes.load(str(legacy / "latent"))
    assert episodes.num_episodes == 2 and episodes.latent_dim == 64 and episodes.num_frames == 40


def test_old_checkpoints_evaluate_with_their_encoder_given(legacy, tmp_path, capsys):
    for name in ("dt", "bc-mlp"):  # bc-mlp's config records the history as `stack`
        out = tmp_path / f"{name}.json"
        assert main(["eval", "--policy", str(legacy / name), "--encoder", str(legacy / "vae"), "--episodes", "1",
                     "--max-steps", "15", "--out", str(out)]) == 0, capsys.readouterr().err
        res = json.loads(out.read_text())
        assert res["episodes"] == 1 and len(res["returns"]) == 1 and res["renderer"] == "exact"


def test_an_old_run_resumes_and_an_old_dataset_trains(legacy, tmp_path, capsys):
    assert main(["train", "dt", "--dataset", str(legacy / "latent"), "--out", str(legacy / "dt"), "--resume",
                 "--steps", "6"]) == 0, capsys.readouterr().err
    assert json.loads((legacy / "dt" / "config.json").read_text())["steps"] == 6
    assert main(["train", "bc", "--dataset", str(legacy / "latent"), "--out", str(tmp_path / "bc"), "--preset",
                 "tiny", "--steps", "2"]) == 0
    assert main(["encode", "--dataset", str(legacy / "raw"), "--vae", str(legacy / "vae"), "--out",
                 str(tmp_path / "latent")]) == 0
    again = LatentEpisodes.load(str(tmp_path / "latent"))
    assert again.num_frames == 40 and again.latent_dim == 64
