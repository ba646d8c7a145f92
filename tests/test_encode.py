"""Issue 5: `ldt encode` writes the latent derivative dataset of docs/datasets.md."""

from __future__ import annotations

import json

import numpy as np
import pytest
from raw_data import POLICIES, write_raw_dataset

from ldt.cli.main import main
from ldt.data.contracts import LATENT_KEY, check_latent_features, folder_hash, read_ldt_meta
from ldt.data.frames import EpisodeFrames
from ldt.models.vae import VAEGAN, preset_config


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return write_raw_dataset(tmp_path_factory.mktemp("raw") / "raw", episodes=3, steps=25, seed=5)


@pytest.fixture(scope="module")
def vae(tmp_path_factory):
    """An (untrained) tiny VAE-GAN checkpoint: encode only needs a deterministic encoder."""
    import torch

    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("vae") / "vae"
    VAEGAN(preset_config("tiny")).save_pretrained(out)
    return out


@pytest.fixture(scope="module")
def latent(raw, vae, tmp_path_factory):
    out = tmp_path_factory.mktemp("lat") / "latent"
    assert main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(out), "--batch-size", "16",
                 "--precision", "fp32"]) == 0  # bit-exact against encode_frames; bf16 is tested below
    return out


@pytest.mark.slow
def test_latent_dataset_opens_in_lerobot_with_source_columns(raw, vae, latent):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = LeRobotDataset("local/raw", root=raw)
    lat = LeRobotDataset("local/latent", root=latent)
    check_latent_features(lat.meta.features, "latent")
    assert lat.meta.video_keys == [] and "observation.image" not in lat.meta.features
    assert len(lat) == len(src) == 75 and lat.meta.total_episodes == 3
    a, b = lat.hf_dataset.with_format("numpy")[:], src.hf_dataset.with_format("numpy")[:]
    assert set(b) <= set(a)
    for key in b:  # index, episode_index, frame_index, timestamp, action, rewards, flags, rtg, seed, policy
        assert np.array_equal(a[key], b[key]), key
    # latents are the encoder's posterior means of the same frames, in the same order
    model = VAEGAN.from_pretrained(str(vae))
    frames = EpisodeFrames(raw)
    want = np.concatenate([model.encode_frames(frames.episode(e), batch_size=16) for e in range(3)])
    assert a[LATENT_KEY].shape == (75, 256) and a[LATENT_KEY].dtype == np.float32
    assert np.array_equal(a[LATENT_KEY], want)
    item = lat[30]
    assert item[LATENT_KEY].shape == (256,) and int(item["episode_index"]) == 1 and int(item["frame_index"]) == 5
    stats = lat.meta.stats[LATENT_KEY]
    assert np.allclose(stats["mean"], want.mean(0), atol=1e-5) and stats["std"].shape == (256,)
    assert "observation.image" not in lat.meta.stats


def test_latent_meta_records_provenance(raw, vae, latent):
    meta = read_ldt_meta(latent)
    assert meta["kind"] == "latent" and meta["latent_dim"] == 256 and meta["latent_shape"] == [4, 8, 8]
    assert meta["transform"] == {"name": "resize_gray", "size": 64, "grayscale": True}
    # local inputs by absolute path, marked local (issue 36: a record that holds from any working folder)
    assert meta["source"]["repo_id"] == str(raw.resolve()) and len(meta["source"]["content_hash"]) == 64
    assert meta["source"]["local"] is True
    assert meta["encoder"] == {"repo_id": str(vae.resolve()), "revision": None, "hash": folder_hash(vae),
                               "local": True}
    assert meta["policies"] == POLICIES and meta["seeds"] == [5, 6, 7]
    card = (latent / "README.md").read_text()
    assert card.startswith("---\n") and "$" not in card.split("```")[0]  # every placeholder filled
    assert folder_hash(vae) in card and "| 0 | `random` | 2 |" in card and "| 1 | `pursuit:skill=1` | 1 |" in card


def test_encode_refuses_existing_out(raw, vae, latent, capsys):
    before = sorted(p.name for p in latent.iterdir())
    assert main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(latent)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert sorted(p.name for p in latent.iterdir()) == before


def test_encode_without_image_names_it(vae, tmp_path, capsys):
    raw = write_raw_dataset(tmp_path / "noimg", episodes=1, steps=3, image=False)
    assert main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(tmp_path / "lat")]) == 2
    assert "'observation.image'" in capsys.readouterr().err
    assert not (tmp_path / "lat").exists()


def test_crash_leaves_no_half_dataset(raw, vae, tmp_path, monkeypatch):
    import lerobot.datasets.dataset_tools as tools

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(tools, "recompute_stats", boom)  # fails after the data files are written
    with pytest.raises(RuntimeError, match="disk full"):
        main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(tmp_path / "lat")])
    assert list(tmp_path.iterdir()) == []


def test_encode_refuses_a_non_vae_checkpoint(raw, tmp_path, capsys):
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "config.json").write_text(json.dumps({"model_type": "dt"}))
    assert main(["encode", "--dataset", str(raw), "--vae", str(tmp_path / "ckpt"), "--out", str(tmp_path / "l")]) == 2
    assert "expected 'vaegan'" in capsys.readouterr().err


def test_bf16_encode_stays_close_to_fp32(raw, vae, latent, tmp_path):
    """bf16 autocast (the `auto` choice on CPUs with AMX / AVX512-BF16) stores float32 latents close to the
    float32 encoding (measured on this untrained tiny VAE: mean error 1.1% of each dim's spread over the frames,
    max 9.5%), and records which precision computed them."""
    out = tmp_path / "bf16"
    assert main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(out), "--precision", "bf16"]) == 0
    from ldt.data.contracts import read_columns

    a = read_columns(latent, [LATENT_KEY])[LATENT_KEY]
    b = read_columns(out, [LATENT_KEY])[LATENT_KEY]
    assert b.dtype == np.float32 and b.shape == a.shape and not np.array_equal(a, b)
    err = np.abs(a - b) / a.std(0).clip(min=1e-6)  # per latent dim, in units of its spread over the frames
    assert float(err.mean()) < 0.03 and float(err.max()) < 0.25, (err.mean(), err.max())
    assert read_ldt_meta(out)["encode_precision"] == "bf16" and read_ldt_meta(latent)["encode_precision"] == "fp32"
