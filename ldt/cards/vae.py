"""The VAE-GAN's card (`ldt train-vae`), with the latent probes' table once `ldt probe --write-card` ran.

The body is templates/vae_card.md; the YAML (tags, datasets, the holdout PSNR / SSIM as a model-index) is
huggingface_hub's ModelCardData, and the shared Hub fields are filled by ldt.cards.checkpoints.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ldt.cards.checkpoints import save_model_card
from ldt.cards.common import render, with_yaml

PROBES_FILE = "probes.json"  # written by `ldt probe --write-card` beside the checkpoint
FIG_RECON = "fig4_reconstructions.png"
FIG_PRIOR = "fig5_prior_samples.png"


def probe_table(result: dict) -> str:
    """Markdown: one row per quantity with its holdout and training R²."""
    rows = [f"Linear probes on `{result['dataset']['repo_id']}` (D = {result['latent_dim']}): ridge fit on "
            f"{result['episodes'] - len(result['holdout_episodes'])} training episodes, R² on "
            f"{len(result['holdout_episodes'])} held-out episodes ({result['frames']} frames in all; on road: "
            f"{result['on_road_frames']}, the frames after the opening zoom with the car within the track's width).",
            "", "| quantity | R² holdout | R² holdout, on road | R² train | std of target | source |",
            "|---|---|---|---|---|---|"]
    for q, p in result["probes"].items():
        on = p.get("r2_holdout_on_road")
        rows.append(f"| {q} | {p['r2_holdout']:.3f} | {'–' if on is None else f'{on:.3f}'} | {p['r2_train']:.3f} | "
                    f"{p['target_std']:.3g} | {p['source']} |")
    return "\n".join(rows)


def _checkpoint_lines(metrics: dict) -> str:
    ck = metrics.get("checkpoint")
    if not ck:
        return ""
    evals = ", ".join(f"{e['step']}: {e['psnr']:.2f}" for e in ck["evaluations"])
    lines = [f"- Checkpoint: step {ck['step']} of {metrics.get('steps')}, chosen on {ck['chosen_on']} "
             f"(evaluations, step: PSNR dB on {ck['evaluations'][-1]['frames']} frames: {evals})"]
    last = metrics.get("last_step")
    if last:
        lines.append(f"- Last step ({last['step']}): PSNR {last['psnr']:.2f} dB, SSIM {last['ssim']:.4f}")
    ae = metrics.get("ae_phase")
    if ae:
        lines.append(f"- End of the AE-only phase (step {ae['step']}): PSNR {ae['psnr']:.2f} dB, SSIM {ae['ssim']:.4f}")
    return "\n".join(lines) + "\n"


def _adversarial_words(config) -> str:
    if not config.adversarial:
        return "; variant `ae`: no adversarial phase (the ablation of the VAE-GAN's discriminator)"
    return (f" + PatchGAN {config.disc_loss} adversarial loss (from step {config.disc_start}, adaptive weight "
            f"x {config.disc_weight}, capped at {config.max_adaptive_weight:g})")


def _probe_section(out: Path) -> str:
    path = out / PROBES_FILE
    if not path.exists():
        return ""
    return "\n## Latent probes (`ldt probe`)\n\n" + probe_table(json.loads(path.read_text())) + "\n"


def _card_data(ds: str, holdout: dict):
    from huggingface_hub import EvalResult, ModelCardData

    def metric(kind: str, value: float, name: str):
        return EvalResult(task_type="image-reconstruction", dataset_type=ds, dataset_name=ds, metric_type=kind,
                          metric_value=value, metric_name=name)

    return ModelCardData(library_name="ldt", tags=["vae-gan", "carracing", "representation-learning"],
                         datasets=[ds], model_name="vaegan",
                         eval_results=[metric("psnr", round(holdout["psnr"], 3), "holdout PSNR (dB)"),
                                       metric("ssim", round(holdout["ssim"], 4), "holdout SSIM")])


def write_vae_card(out: Path, config, metrics: dict) -> None:
    """README.md of a VAE-GAN checkpoint from its config (a VAEGANConfig, given by the caller: cards import no
    model package) and train-vae's metrics."""
    h = metrics["holdout"]
    dataset = config.dataset or {}
    ds = dataset.get("repo_id", "unknown")
    c, hh, w = config.latent_shape
    t = config.obs_transform
    body = render(
        "vae_card.md", size=t.size, colour="grayscale" if t.grayscale else "RGB", latent_shape=f"{c}x{hh}x{w}",
        latent_dim=c * hh * w, rec_loss=config.rec_loss.upper(), perceptual=config.perceptual,
        bar_words=f" (the indicator bar's rows weighted {config.bar_weight:g}x)" if config.bar_weight != 1.0 else "",
        kl_weight=config.kl_weight, adversarial_words=_adversarial_words(config), dataset=ds,
        revision=dataset.get("revision"), steps=metrics.get("steps"), batch_size=config.batch_size,
        holdout_episodes=metrics.get("holdout_episodes"), psnr=f"{h['psnr']:.2f}", ssim=f"{h['ssim']:.4f}",
        frames=h["frames"], checkpoint_lines=_checkpoint_lines(metrics), probe_section=_probe_section(Path(out)),
        fig_recon=FIG_RECON, fig_prior=FIG_PRIOR)
    save_model_card(out, with_yaml(_card_data(ds, h), body), dataclasses.asdict(config), kind="encoder")


__all__ = ["PROBES_FILE", "FIG_RECON", "FIG_PRIOR", "probe_table", "write_vae_card"]
