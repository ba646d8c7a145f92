"""The world model's card (`ldt train-world-model`): what it predicts, its data and encoder, the report card."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ldt.cards.checkpoints import save_model_card
from ldt.cards.common import with_yaml


def _fmt(value) -> str:
    return "–" if value is None else f"{value:.3f}"


def _error_table(errors: dict) -> str:
    hs = sorted(int(h) for h in errors.get("model", {}))
    if not hs:
        return "(no held-out episode is long enough for an open-loop rollout)"
    rows = ["| horizon | world model | copy last latent | linear model |", "|---|---|---|---|"]
    rows += [f"| {h} | {errors['model'][h]:.4f} | {errors['copy_last'][h]:.4f} | {errors['linear'][h]:.4f} |"
             for h in hs]
    return "\n".join(rows)


def _decoded(decoded: dict | None) -> str:
    if not decoded:
        return ""
    if "skipped" in decoded:
        return f"Decoded frames: not drawn ({decoded['skipped']}).\n"
    hs = sorted(decoded["psnr"], key=int)
    return ("In pixels (" + str(decoded["starts"]) + " rollouts): PSNR of the imagined latents decoded by the VAE-GAN "
            "against the real latents decoded by it (the world model's error alone, not the VAE-GAN's):\n\n"
            "| horizon | " + " | ".join(str(h) for h in hs) + " |\n|---|" + "---|" * len(hs) + "\n"
            "| PSNR (dB) | " + " | ".join(f"{decoded['psnr'][h]:.1f}" for h in hs) + " |\n\n"
            f"![real vs imagined frames]({decoded['figure']})\n")


def _replayed(replayed: dict) -> str:
    if not replayed:
        return ""
    rows = ["The return a dream predicts, against the real one: the model replays each held-out episode's real "
            "actions from its real prefix, open loop. A correlation near 0 means a dream's returns rank nothing.",
            "", "| steps | episodes | predicted return | real return | correlation across episodes |",
            "|---|---|---|---|---|"]
    rows += [f"| {h} | {v['episodes']} | {v['predicted']:.1f} | {v['real']:.1f} | {_fmt(v['correlation'])} |"
             for h, v in sorted(replayed.items(), key=lambda kv: int(kv[0]))]
    return "\n".join(rows) + "\n"


def write_world_card(out: Path, config, metrics: dict) -> None:
    from huggingface_hub import ModelCardData

    ds = (config.dataset or {}).get("repo_id", "unknown")
    enc = (config.encoder or {}).get("repo_id", "unknown")
    term = _fmt(metrics.get("termination_auroc"))
    if metrics.get("termination_auroc") is None:  # no positive label: CarRacing's episodes mostly truncate
        term += f" ({metrics.get('holdout_terminations', 0)} held-out episodes terminate)"
    body = f"""# World model in the latent space of `{enc}`

An ensemble of {config.ensemble} MLPs ({config.n_layer} × {config.hidden_size}, SiLU) that reads the last
{config.history} steps of (latent, action, previous reward) and predicts the next latent as a diagonal Gaussian
(its change, in units of the data's step size), the reward and whether the episode terminates (off the track or a
finished lap; not the step limit). Trained by `ldt train-world-model` on `{ds}` for {metrics.get('steps')} steps
({metrics.get('cpu_seconds')} CPU-s), each member on its own draw of windows, with a one-step and a
{config.horizon}-step open-loop loss. The members' disagreement is the uncertainty a dream stops at
({_fmt(config.stop_uncertainty)}: its 95th percentile on held-out frames).

## Report card ({len(metrics.get('holdout_episodes', []))} held-out episodes, {metrics.get('holdout_frames')} frames)

Open-loop latent error (mean squared, in units of each dimension's spread), real actions, {metrics.get('open_loop_starts')} starts:

{_error_table(metrics.get('open_loop_error', {}))}

| | value |
|---|---|
| reward correlation (one step) | {_fmt(metrics.get('reward_correlation'))} |
| tile-event AUROC (reward > 0) | {_fmt(metrics.get('tile_event_auroc'))} |
| termination AUROC | {term} |
| uncertainty vs one-step error, Spearman | {_fmt(metrics.get('uncertainty_error_spearman'))} |

![open-loop error](open_loop_error.png)

{_replayed(metrics.get('replayed_returns', {}))}
{_decoded(metrics.get('decoded'))}
Drive a latent policy in it with `ldt eval --policy DT --world-model THIS`.
"""
    data = ModelCardData(library_name="ldt", tags=["world-model", "model-based-rl", "carracing"], datasets=[ds])
    save_model_card(out, with_yaml(data, body), dataclasses.asdict(config), kind="checkpoint")


__all__ = ["write_world_card"]
