"""Figures of the VAE-GAN: reconstructions beside their inputs, prior samples, and a latent-traversal strip.

Images are upscaled by whole pixels (nearest neighbour) and placed at their exact pixel size, so a
reader sees what the model sees: no smoothing hides a lost indicator bar or invents one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ldt.core.blas import single_threaded_blas
from ldt.env.factory import bar_rows

GAP = 6
BG = 255


def upscale(img: np.ndarray, k: int) -> np.ndarray:
    """(H, W, C) uint8 -> (kH, kW, 3) uint8, each pixel a k x k block (gray made RGB)."""
    img = np.asarray(img)
    if img.shape[-1] == 1:
        img = np.repeat(img, 3, axis=-1)
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def bar(img: np.ndarray) -> np.ndarray:
    """The indicator-bar rows of a (H, W, C) frame."""
    return img[img.shape[0] - bar_rows(img.shape[0]):]


def _canvas(h: int, w: int) -> np.ndarray:
    return np.full((h, w, 3), BG, np.uint8)


def _save(canvas: np.ndarray, path: Path, labels: list[tuple[int, int, str]], top: int) -> None:
    """Write `canvas` at its exact pixel size with text labels (x, y from the top, text) in a `top`-px header."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = canvas.shape[:2]
    full = np.concatenate([_canvas(top, w), canvas]) if top else canvas
    fig = plt.figure(figsize=(w / 100, (h + top) / 100), dpi=100)
    fig.figimage(full, 0, 0, origin="upper")
    for x, y, text in labels:
        fig.text(x / w, 1 - y / (h + top), text, fontsize=8, va="top", ha="left")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_reconstructions(gt: np.ndarray, rec: np.ndarray, path: Path, scale: int = 4, bar_scale: int = 8) -> None:
    """One row per frame: input | reconstruction | |error| x4, each at `scale`, and both indicator bars at
    `bar_scale` (input above, reconstruction below). gt, rec: (N, S, S, C) uint8."""
    n, s = len(gt), gt.shape[1]
    big, bh = s * scale, bar_rows(s) * bar_scale
    bw = s * bar_scale
    row_h = max(big, 2 * bh + GAP)
    width = 3 * (big + GAP) + bw
    canvas = _canvas(n * (row_h + GAP), width)
    for i in range(n):
        y = i * (row_h + GAP)
        err = np.clip(4 * np.abs(gt[i].astype(np.int16) - rec[i].astype(np.int16)), 0, 255).astype(np.uint8)
        for j, img in enumerate((gt[i], rec[i], err)):
            canvas[y:y + big, j * (big + GAP):j * (big + GAP) + big] = upscale(img, scale)
        x = 3 * (big + GAP)
        canvas[y:y + bh, x:x + bw] = upscale(bar(gt[i]), bar_scale)
        canvas[y + bh + GAP:y + 2 * bh + GAP, x:x + bw] = upscale(bar(rec[i]), bar_scale)
    labels = [(2, 2, "input"), (big + GAP + 2, 2, "reconstruction"), (2 * (big + GAP) + 2, 2, "|error| x4"),
              (3 * (big + GAP) + 2, 2, f"indicator bar x{bar_scale}: input (top), reconstruction (below)")]
    _save(canvas, path, labels, top=16)


def _grid(images: np.ndarray, cols: int, scale: int) -> np.ndarray:
    s = images.shape[1] * scale
    rows = -(-len(images) // cols)
    canvas = _canvas(rows * (s + GAP), cols * (s + GAP))
    for k, img in enumerate(images):
        r, c = divmod(k, cols)
        canvas[r * (s + GAP):r * (s + GAP) + s, c * (s + GAP):c * (s + GAP) + s] = upscale(img, scale)
    return canvas


def fitted_gaussian_samples(latents: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n draws from a full-covariance Gaussian fitted to encoded frames (the aggregate posterior), (n, D)."""
    z = np.asarray(latents, np.float64)
    cov = np.cov(z, rowvar=False) + 1e-6 * np.eye(z.shape[1])
    with single_threaded_blas():  # its SVD, threaded beside torch's spinning threads, can stall: ldt/core/blas.py
        return np.random.default_rng(seed).multivariate_normal(z.mean(0), cov, size=n).astype(np.float32)


def save_prior_samples(model, path: Path, latents: np.ndarray | None = None, n: int = 16, scale: int = 2) -> None:
    """Left: z ~ N(0, I) decoded. Right (when `latents` are given): z from a Gaussian fitted to encoded
    holdout frames, which shows what the decoder makes of the region the encoder actually uses."""
    panels = [(_grid(model.sample_prior(n, generator=torch.Generator().manual_seed(0)), 4, scale),
               "prior z ~ N(0, I)")]
    if latents is not None and len(latents) > 1:
        panels.append((_grid(model.decode_latents(fitted_gaussian_samples(latents, n)), 4, scale),
                       "z ~ N(mean, cov) of encoded holdout frames"))
    h = max(p.shape[0] for p, _ in panels)
    canvas = _canvas(h, sum(p.shape[1] + 3 * GAP for p, _ in panels))
    labels, x = [], 0
    for p, text in panels:
        canvas[:p.shape[0], x:x + p.shape[1]] = p
        labels.append((x + 2, 2, text))
        x += p.shape[1] + 3 * GAP
    _save(canvas, path, labels, top=16)


def save_traversal(model, latents: np.ndarray, probe: dict, path: Path, name: str, steps: int = 8,
                   scale: int = 3) -> None:
    """Decode z0 + t * w / |w|^2 for a ridge probe w, so the probe's prediction sweeps mean ± 2 std of its target.

    z0 is the frame whose prediction is nearest the target's mean; each tile is labelled with the
    prediction it was made for. latents: (N, D); probe: an entry of `ldt.cli.probe.fit_probes`.
    """
    w = np.asarray(probe["coef"], np.float64)
    z = np.asarray(latents, np.float64)
    pred = z @ w + probe["intercept"]
    z0 = z[int(np.argmin(np.abs(pred - probe["target_mean"])))]
    p0 = float(z0 @ w + probe["intercept"])
    values = probe["target_mean"] + probe["target_std"] * np.linspace(-2, 2, steps)
    zs = np.stack([z0 + (v - p0) * w / max(float(w @ w), 1e-12) for v in values]).astype(np.float32)
    frames = model.decode_latents(zs)                                     # (steps, S, S, C)
    s = frames.shape[1] * scale
    canvas = _canvas(s, steps * (s + GAP))
    labels = []
    for k, img in enumerate(frames):
        canvas[:, k * (s + GAP):k * (s + GAP) + s] = upscale(img, scale)
        labels.append((k * (s + GAP) + 2, 2, f"{name} {values[k]:.3g}"))
    _save(canvas, path, labels, top=16)
