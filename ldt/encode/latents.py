"""A raw dataset's frames through an encoder: the (N, D) latents `ldt encode` stores, one episode at a time.

The library half of `ldt encode`: the verb (ldt/cli/encode.py) and its shards (ldt/encode/shards.py) both call
`encode_latents`, so the latents are the same whether one process or N tasks compute them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.core.errors import ContractError
from ldt.data.frames import EpisodeFrames
from ldt.core.precision import autocast


def device_of(model):
    """The torch device of a model's parameters (cpu for a model without any)."""
    import torch  # lazy: `ldt --help` and the verbs' argument parsing never load torch

    params = model.parameters() if hasattr(model, "parameters") else iter(())
    return next(iter(params), torch.empty(0)).device


def encode_latents(source_root: Path, model, batch_size: int = 256, progress: bool = True,
                   precision: str = "fp32", episodes: range | None = None) -> np.ndarray:
    """Posterior means of every frame, (N, D) float32, row i = the frame with global `index` i.

    `precision` bf16 runs the encoder's convolutions under bf16 autocast; the latents are stored float32.
    `episodes` (a range): only their frames, row 0 = the first one's first frame (an encode shard).
    """
    frames = EpisodeFrames(source_root)
    eps = range(int(frames.meta.total_episodes)) if episodes is None else episodes
    base = int(frames.meta.episodes[eps[0]]["dataset_from_index"]) if len(eps) else 0
    n = (int(frames.meta.episodes[eps[-1]]["dataset_to_index"]) - base) if len(eps) else 0
    out = np.empty((n, model.latent_dim), np.float32)
    for ep, video in frames.iter_episodes(eps, progress=progress, desc="encoding episodes"):
        info = frames.meta.episodes[ep]
        lo, hi = int(info["dataset_from_index"]), int(info["dataset_to_index"])
        if hi - lo != len(video):
            raise ContractError(f"{source_root}: episode {ep} has {hi - lo} rows but {len(video)} video frames")
        with autocast(precision, device_of(model)):
            out[lo - base:hi - base] = model.encode_frames(video, batch_size=batch_size)
    return out


__all__ = ["device_of", "encode_latents"]
