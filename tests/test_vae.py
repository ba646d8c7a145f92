"""Issue 5: the VAE-GAN, `ldt train-vae` and its checkpoint contract."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from raw_data import write_raw_dataset

from ldt.cli.main import main
from ldt.env.factory import ObsTransform
from ldt.data.frames import EpisodeFrames
from ldt.models.vae import VAEGAN, VAEGANConfig, preset_config
from ldt.models.vae.metrics import psnr, ssim


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return write_raw_dataset(tmp_path_factory.mktemp("raw") / "raw", episodes=3, steps=30)


@pytest.fixture(scope="module")
def trained(raw, tmp_path_factory):
    """The tiny preset, trained 20 steps, then resumed to 40 (the resume path is part of the contract)."""
    out = tmp_path_factory.mktemp("vae") / "vae"
    args = ["train-vae", "--dataset", str(raw), "--out", str(out), "--threads", "1"]
    assert main([*args, "--preset", "tiny", "--steps", "20"]) == 0
    first = json.loads((out / "metrics.json").read_text())
    assert main([*args, "--resume", "--steps", "40"]) == 0
    return out, first


def test_episode_frames_match_lerobot_reader(raw):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    frames = EpisodeFrames(raw)
    ds = LeRobotDataset("local/raw", root=raw)
    ep1 = frames.episode(1)
    assert ep1.shape == (30, 96, 96, 3) and ep1.dtype == np.uint8
    for t in (0, 17, 29):
        ref = (ds[30 + t]["observation.image"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        assert np.array_equal(ep1[t], ref)


@pytest.mark.slow
def test_training_lowers_reconstruction_loss_and_resumes(trained):
    out, first = trained
    metrics = json.loads((out / "metrics.json").read_text())
    hist = metrics["history"]
    assert first["steps"] == 20 and metrics["steps"] == 40
    # resume continued the same history instead of starting over
    assert [h["step"] for h in hist][:len(first["history"])] == [h["step"] for h in first["history"]]
    start, end = hist[0]["loss/rec"], np.mean([h["loss/rec"] for h in hist[-2:]])
    assert end < 0.5 * start, (start, end)
    assert "loss/g_adv" in hist[-1] and "loss/disc" in hist[-1]  # the adversarial game ran after disc_start
    h = metrics["holdout"]
    assert metrics["holdout_episodes"] and h["frames"] == 30  # one whole episode of 3 held out
    assert 12.0 < h["psnr"] < 60.0 and 0.0 < h["ssim"] <= 1.0


def test_checkpoint_contract(trained, raw):
    out, _ = trained
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["model_type"] == "vaegan" and cfg["latent_shape"] == [4, 8, 8]
    assert cfg["transform"] == ObsTransform().to_dict() and cfg["dataset"]["repo_id"] == str(raw)
    card = (out / "README.md").read_text()
    assert str(raw) in card and "PSNR" in card and "SSIM" in card
    for fig in ("fig4_reconstructions.png", "fig5_prior_samples.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert list((out / "logs").glob("events.out.tfevents.*"))
    assert (out / "training_state" / "state.pt").exists()


def test_from_pretrained_round_trip_identical(trained, raw, tmp_path):
    out, _ = trained
    model = VAEGAN.from_pretrained(str(out))
    assert model.latent_dim == 256 and model.transform == ObsTransform()
    frames = EpisodeFrames(raw).episode(0)
    z = model.encode_frames(frames, batch_size=7)
    assert z.shape == (30, 256) and z.dtype == np.float32
    assert np.array_equal(z, model.encode_frames(frames, batch_size=7))  # posterior mean: deterministic
    # one frame at a time (as online evaluation encodes) agrees up to float rounding of batched convs
    assert np.allclose(model.encode_frames(frames[:3], batch_size=1), z[:3], atol=1e-5)
    model.save_pretrained(tmp_path / "copy")
    again = VAEGAN.from_pretrained(str(tmp_path / "copy"))
    assert again.config == model.config
    assert np.array_equal(again.encode_frames(frames, batch_size=7), z)
    assert np.array_equal(again.decode_latents(z[:4]), model.decode_latents(z[:4]))
    for (k, a), (_, b) in zip(model.state_dict().items(), again.state_dict().items()):
        assert torch.equal(a, b), k


def test_train_vae_without_image_names_it(tmp_path, capsys):
    raw = write_raw_dataset(tmp_path / "noimg", episodes=1, steps=3, image=False)
    assert main(["train-vae", "--dataset", str(raw), "--out", str(tmp_path / "v"), "--preset", "tiny"]) == 2
    assert "'observation.image'" in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


def test_train_vae_refuses_existing_out(raw, tmp_path, capsys):
    (tmp_path / "v").mkdir()
    (tmp_path / "v" / "notes.txt").write_text("not ldt's\n")  # an empty folder is taken (ldt.core.runs.claim)
    assert main(["train-vae", "--dataset", str(raw), "--out", str(tmp_path / "v")]) == 2
    assert "already exists" in capsys.readouterr().err


def test_config_shapes_and_presets():
    cfg = VAEGANConfig(latent_channels=16, channels=(32, 64, 128, 128))
    assert cfg.latent_shape == [16, 4, 4] and cfg.latent_dim == 256
    model = VAEGAN(preset_config("tiny", latent_channels=2))
    assert model.latent_dim == 128 and model.sample_prior(3).shape == (3, 64, 64, 1)
    with pytest.raises(ValueError, match="rec_loss"):
        VAEGANConfig(rec_loss="l3")
    with pytest.raises(ValueError, match="unknown VAE preset"):
        preset_config("huge")


def test_psnr_and_ssim_values():
    x = torch.rand(2, 1, 32, 32, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(ssim(x, x), torch.ones(2))
    assert torch.allclose(psnr(torch.zeros(1, 1, 8, 8), torch.full((1, 1, 8, 8), 0.1)), torch.tensor([20.0]))
    # constant images: SSIM reduces to the luminance term (2ab + c1) / (a^2 + b^2 + c1)
    a, b, c1 = 0.2, 0.6, 0.01 ** 2
    s = ssim(torch.full((1, 1, 16, 16), a), torch.full((1, 1, 16, 16), b))
    assert s.item() == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), rel=1e-4)
    noisy = (x + 0.2 * torch.randn(x.shape, generator=torch.Generator().manual_seed(1))).clamp(0, 1)
    assert (ssim(x, noisy) < 0.9).all() and (ssim(x, noisy) > ssim(x, torch.rand_like(x))).all()


def _train(raw, out, precision="fp32", **overrides):
    from ldt.hub import resolve_dataset
    from ldt.training.vae import train_vae

    return train_vae(resolve_dataset(str(raw)), out, preset_config("tiny", **overrides), progress=False,
                     precision=precision)


@pytest.mark.slow
def test_a_diverging_adversarial_phase_keeps_the_best_holdout_checkpoint(raw, tmp_path):
    """A discriminator made to win (adaptive weight x 1e4) wrecks the reconstructions after disc_start;
    the checkpoint left at the top level is the best holdout evaluation, not the wrecked last step."""
    from ldt.training.vae import STATE_DIR
    from ldt.training.vae import evaluate
    from ldt.data.frames import load_transformed

    out = tmp_path / "vae"
    m = _train(raw, out, steps=60, disc_start=30, eval_every=10, disc_weight=1e4)
    evals = {e["step"]: e["psnr"] for e in m["checkpoint"]["evaluations"]}
    assert sorted(evals) == [10, 20, 30, 40, 50, 60]
    best = max(evals, key=evals.get)
    assert m["checkpoint"]["step"] == best == 30 and m["ae_phase"]["step"] == 30  # the AE phase's end won
    assert m["last_step"]["psnr"] < m["holdout"]["psnr"] - 2.0  # the divergence did happen
    hold = load_transformed(EpisodeFrames(raw), ObsTransform(), m["holdout_episodes"])
    kept = VAEGAN.from_pretrained(str(out))
    assert evaluate(kept, hold)["psnr"] == pytest.approx(m["holdout"]["psnr"], abs=1e-4)
    last = VAEGAN(kept.config)
    last.load_state_dict(torch.load(out / STATE_DIR / "state.pt", weights_only=False)["model"])
    assert evaluate(last, hold)["psnr"] == pytest.approx(m["last_step"]["psnr"], abs=1e-4)  # resume: the last state
    card = (out / "README.md").read_text()
    assert "Checkpoint: step 30 of 60, chosen on holdout psnr" in card and "Last step (60)" in card


def test_ae_variant_never_trains_the_discriminator(raw, tmp_path):
    out = tmp_path / "ae"
    assert main(["train-vae", "--dataset", str(raw), "--out", str(out), "--preset", "tiny", "--variant", "ae",
                 "--steps", "30", "--threads", "1", "--precision", "fp32"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert not any("loss/g_adv" in h or "loss/disc" in h for h in m["history"]) and m["ae_phase"] is None
    assert m["history"][-1]["loss/rec"] < 0.5 * m["history"][0]["loss/rec"]
    torch.manual_seed(0)
    fresh = VAEGAN(preset_config("tiny", variant="ae"))  # train-vae seeds torch with the config's seed (0)
    kept = VAEGAN.from_pretrained(str(out))
    assert kept.config.variant == "ae" and "variant `ae`" in (out / "README.md").read_text()
    for (k, a), (_, b) in zip(fresh.discriminator.state_dict().items(), kept.discriminator.state_dict().items()):
        assert torch.equal(a, b), k  # the fixed random features the perceptual term uses
    assert not torch.equal(fresh.decoder.conv_out.weight, kept.decoder.conv_out.weight)


@pytest.mark.slow
def test_bf16_training_matches_fp32_within_tolerance(raw, tmp_path):
    """The same tiny run (AE and adversarial phases) under bf16 autocast and in float32: every logged loss
    within 3% relative, holdout PSNR within 0.3 dB (measured: <1% and 0.01 dB at 40 steps)."""
    a = _train(raw, tmp_path / "fp32", "fp32", steps=30)
    b = _train(raw, tmp_path / "bf16", "bf16", steps=30)
    assert a["precision"] == "fp32" and b["precision"] == "bf16"
    assert [h["step"] for h in a["history"]] == [h["step"] for h in b["history"]]
    for x, y in zip(a["history"], b["history"]):
        for k in ("loss/rec", "loss/kl", "loss/perceptual", "loss/g_adv", "loss/disc"):
            if k in x:
                assert abs(x[k] - y[k]) <= 0.03 * abs(x[k]) + 1e-6, (x["step"], k, x[k], y[k])
    assert abs(a["holdout"]["psnr"] - b["holdout"]["psnr"]) < 0.3
    assert VAEGAN.from_pretrained(str(tmp_path / "bf16")).decoder.conv_out.weight.dtype == torch.float32


def test_bar_weight_counts_the_indicator_rows_that_many_times(raw, tmp_path):
    from ldt.models.vae.losses import reconstruction_loss

    x = torch.zeros(2, 1, 64, 64)
    in_bar, above = x.clone(), x.clone()
    in_bar[..., 60, 3] = 1.0   # an error in the bottom eighth (rows 56-63 of 64): the speed bar's place
    above[..., 40, 3] = 1.0    # the same error on the road
    plain = reconstruction_loss(x, in_bar, "l1")
    assert reconstruction_loss(x, above, "l1") == plain == 1 / (64 * 64)
    mean_w = (56 + 8 * 10) / 64
    assert torch.isclose(reconstruction_loss(x, in_bar, "l1", 10.0), plain * 10 / mean_w)
    assert torch.isclose(reconstruction_loss(x, above, "l1", 10.0), plain / mean_w)
    assert torch.isclose(reconstruction_loss(x, x + 0.5, "l2", 10.0), torch.tensor(0.25))  # uniform: unchanged
    # the flag reaches config.json; a non-positive weight is refused at parse time
    out = tmp_path / "vae"
    assert main(["train-vae", "--dataset", str(raw), "--out", str(out), "--preset", "tiny", "--steps", "2",
                 "--threads", "1", "--bar-weight", "4"]) == 0
    assert json.loads((out / "config.json").read_text())["bar_weight"] == 4.0
    assert "indicator bar's rows weighted 4x" in (out / "README.md").read_text()
    assert main(["train-vae", "--dataset", str(raw), "--out", str(tmp_path / "v2"), "--bar-weight", "0"]) == 2
    assert not (tmp_path / "v2").exists()
