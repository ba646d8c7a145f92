"""An open-loop rollout of a world model from real histories with the real actions: its report card reads the
latent error along it (world_report), and its decoded frames (world_frames)."""

from __future__ import annotations

import numpy as np
import torch

from ldt.data.transitions import Transitions

HORIZONS = (1, 5, 15, 50)


def rollout(model, data: Transitions, starts: np.ndarray, steps: int):
    """Open loop from real histories at `starts` with the real actions: yields (k, prediction) for k = 1..steps,
    each prediction the ensemble's k-step-ahead latent, reward and termination (its own outputs fed back)."""
    z, a, r, m = data.history(starts, model.config.history)
    for k in range(1, steps + 1):
        out = model.step(z, a, r, m)
        yield k, out
        z = torch.cat([z[:, 1:], out["z"].unsqueeze(1)], dim=1)
        a = torch.cat([a[:, 1:], data.a[starts + k].unsqueeze(1)], dim=1)
        r = torch.cat([r[:, 1:], out["reward"].unsqueeze(1)], dim=1)
        m = torch.cat([m[:, 1:], torch.ones_like(m[:, :1])], dim=1)


__all__ = ["HORIZONS", "rollout"]
