"""The world model in pixels: imagined latents decoded by the VAE-GAN the latents came from, beside the real
latents decoded by it, at horizons 1, 5, 15, 50 of an open-loop rollout with the real actions. PSNR per horizon
and a strip of frames (imagined_frames.png). Two decodings are compared, not a decoding and the camera frame, so
the number is the world model's error alone, without the VAE-GAN's own reconstruction error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ldt.core.errors import LdtError
from ldt.data.transitions import Transitions
from ldt.evaluation.rollout import HORIZONS, rollout

STARTS = 32   # rollouts decoded (the card stays cheap)
FIGURE = "imagined_frames.png"


def _decoder(encoder: dict):
    """The recorded encoder, loaded on the CPU and checked against its hash; (model, None) or (None, why not)."""
    from ldt.models.encoders import load_encoder

    if not encoder.get("repo_id"):
        return None, "the latent dataset records no encoder"
    try:
        def verify(found: str) -> None:
            if encoder.get("hash") and found != encoder["hash"]:
                raise LdtError(f"its hash {found[:12]}… is not the recorded {encoder['hash'][:12]}…")

        vae, _, _ = load_encoder(encoder["repo_id"], device="cpu", verify=verify)
    except (LdtError, FileNotFoundError) as err:
        return None, f"encoder {encoder['repo_id']} not loaded here: {str(err).splitlines()[0]}"
    if not hasattr(vae, "decode_latents"):
        return None, f"encoder {encoder['repo_id']} has no decoder"
    return vae, None


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Mean per-frame PSNR (dB) of two (N, H, W, C) uint8 batches."""
    from ldt.models.vae.metrics import psnr

    x, y = (torch.from_numpy(v).permute(0, 3, 1, 2).float() / 255.0 for v in (a, b))
    return float(psnr(x, y).clamp(max=100.0).mean())  # identical frames: +inf, held at 100 dB


def decoded_frames(model, data: Transitions, hold_eps, out: Path) -> dict:
    """{"psnr": {horizon: dB}, "starts": n, "figure": name}, or {"skipped": why} when there is no decoder."""
    vae, why = _decoder(dict(model.config.encoder or {}))
    if vae is None:
        return {"skipped": why}
    hold = data.rows_of(hold_eps)
    longest = max((h for h in HORIZONS if np.any(hold + h < data.end[hold])), default=None)
    if longest is None:
        return {"skipped": "no held-out episode long enough for an open-loop rollout"}
    horizons = [h for h in HORIZONS if h <= longest]
    starts = hold[hold + longest < data.end[hold]]
    starts = starts[:: max(1, len(starts) // STARTS)][:STARTS]
    real, imagined = {}, {}
    with torch.no_grad():
        for k, pred in rollout(model, data, starts, longest):
            if k in horizons:
                real[k] = vae.decode_latents(data.z[starts + k].numpy())
                imagined[k] = vae.decode_latents(pred["z"].numpy())
    _figure(real, imagined, out / FIGURE)
    return {"psnr": {h: _psnr(imagined[h], real[h]) for h in horizons}, "starts": int(len(starts)), "figure": FIGURE}


def _figure(real: dict, imagined: dict, path: Path) -> None:
    """One rollout: the real latents decoded (top) and the imagined ones (bottom), a column per horizon."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hs = sorted(real)
    fig, axes = plt.subplots(2, len(hs), figsize=(1.6 * len(hs) + 0.6, 3.6), squeeze=False)
    for j, h in enumerate(hs):
        for i, (name, frames) in enumerate((("real", real), ("imagined", imagined))):
            ax = axes[i][j]
            img = frames[h][0].squeeze(-1) if frames[h][0].shape[-1] == 1 else frames[h][0]  # a grey VAE-GAN
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"+{h}", fontsize=9)
            if j == 0:
                ax.set_ylabel(name, fontsize=9)
    fig.suptitle("decoded by the VAE-GAN: real latents vs the world model's, steps ahead", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["decoded_frames", "FIGURE"]
