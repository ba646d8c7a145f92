"""Issue 37 (data by id): a study runs on a latent dataset pulled from the Hub, as `ldt push --with-inputs` left it,
and gives the rows it gives on the local folder; it makes no data, so it resumes whatever CPU the machine has."""

from __future__ import annotations

import json
import shutil

from pathlib import Path

import pytest
from results_text import without_cpu

from ldt.cli.main import main

LEGACY = Path(__file__).parent / "fixtures" / "legacy"  # a 2-episode raw dataset and its VAE-GAN (< 1 MB)

USER = "ldt-user"  # the loopback Hub's user (tests/hub_server.py)
STUDY = """
name = "by-id"
data_preset = "tiny"
episodes = 2
train_preset = "tiny"
train_flags = []
snapshots = 1
val_episodes = 1
val_renderer = "fast"
select_fractions = [1.0]
test_episodes = 2
scaling_test_episodes = 2
max_steps = 20

[[methods]]
name = "bc"
model = "bc"
batch_size = 16
steps = 4
seeds = 1
"""


def _rows(out):
    return without_cpu((out / "results.md").read_text())  # a row's CPU-h is a timing, not a result


@pytest.mark.slow
def test_a_study_on_data_pulled_by_id_gives_the_local_rows_in_a_fresh_cache_on_any_cpu(loopback_hub, tmp_path,
                                                                                      monkeypatch):
    from huggingface_hub import constants

    here = tmp_path / "project"
    for name in ("raw", "vae"):
        shutil.copytree(LEGACY / name, here / name)
    config = json.loads((here / "vae" / "config.json").read_text())  # trained on this project's raw copy
    (here / "vae" / "config.json").write_text(json.dumps({**config, "dataset": {"repo_id": str(here / "raw"),
                                                                               "revision": None}}))
    latent = here / "latent"
    assert main(["encode", "--dataset", str(here / "raw"), "--vae", str(here / "vae"), "--out", str(latent)]) == 0
    preset = tmp_path / "by_id" / "preset.toml"
    preset.parent.mkdir()
    preset.write_text(STUDY)
    local = tmp_path / "local"
    assert main(["benchmark", "--preset", str(preset), "--dataset", str(latent), "--out", str(local),
                 "--workers", "1"]) == 0
    assert "| bc | 1 × 2 |" in _rows(local)
    assert main(["push", str(latent), "--repo-id", f"{USER}/by-id-latent", "--with-inputs"]) == 0
    revision = loopback_hub.repo(f"{USER}/by-id-latent", "dataset").branches["main"]

    # another machine: an empty Hub cache, and the project's folders gone, so only the ids can be read
    fresh = tmp_path / "fresh_hf"
    monkeypatch.setenv("HF_HOME", str(fresh))
    monkeypatch.setenv("HF_HUB_CACHE", str(fresh / "hub"))
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(fresh / "hub"))
    shutil.move(here, tmp_path / "moved_away")
    pulled = tmp_path / "pulled"
    argv = ["benchmark", "--preset", str(preset), "--dataset", f"{USER}/by-id-latent", "--out", str(pulled),
            "--workers", "1"]
    assert main(argv) == 0
    assert _rows(pulled) == _rows(local)
    settings = json.loads((pulled / "benchmark.json").read_text())["settings"]
    assert settings["dataset"] == f"{USER}/by-id-latent@{revision}"  # the pin: the id at its commit ...
    trained = json.loads((pulled / "runs" / "e2" / "bc" / "seed0" / "config.json").read_text())
    assert f"{USER}/by-id-latent" in json.dumps(trained) and "fresh_hf" not in json.dumps(trained)  # it travels
    pinned = json.loads((pulled / "data_hash.json").read_text())
    assert pinned["latent"] == json.loads((local / "data_hash.json").read_text())["latent"]  # ... and its content

    # resumed where the CPU differs from the one that started it: no data to remake, so nothing is refused
    (pulled / "data_hash.json").write_text(json.dumps({**pinned, "cpu": {"model": "elsewhere", "isa": ["amx_bf16"]}}))
    shutil.rmtree(pulled / "logs")
    assert main(argv) == 0
    assert not list(pulled.glob("logs/*.log")) and _rows(pulled) == _rows(local)  # every cell already recorded
