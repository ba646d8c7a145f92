"""WorldModel: E ensemble members in one module (batched weights), each an MLP from the last `history` steps of
(latent, action, reward) to the next latent's change as a diagonal Gaussian, the reward and a termination logit.

Inputs and targets are normalised with the training data's statistics, stored as buffers (they travel with the
weights). `step` is the one-step prediction a dream advances by; `members` gives every member's, whose spread
(the disagreement of their means) is the uncertainty the dream stops on.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
from huggingface_hub import PyTorchModelHubMixin

from ldt.models.world.configuration_world import WorldModelConfig

HUB_KWARGS = dict(library_name="ldt", tags=["world-model", "model-based-rl", "carracing", "ldt"],
                  repo_url="https://github.com/ldt-project/ldt")


class EnsembleLinear(nn.Module):
    """E independent linear layers applied at once: (E, B, in) -> (E, B, out)."""

    def __init__(self, members: int, d_in: int, d_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(d_in)  # nn.Linear's default init, per member
        self.weight = nn.Parameter(torch.empty(members, d_in, d_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, d_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class WorldModel(nn.Module, PyTorchModelHubMixin, **HUB_KWARGS):
    config_class = WorldModelConfig  # a registered variant (ldt.models.registry) brings its own

    def __init__(self, config: WorldModelConfig):
        super().__init__()
        config = self.config_class.from_dict(config) if isinstance(config, dict) else config
        self.config = c = config
        d, e = int(c.latent_dim), int(c.ensemble)
        width = c.history * (d + c.act_dim + 1)
        layers, n_in = [], width
        for _ in range(c.n_layer):
            layers += [EnsembleLinear(e, n_in, c.hidden_size), nn.SiLU()]
            n_in = c.hidden_size
        self.trunk = nn.Sequential(*layers)
        self.out = EnsembleLinear(e, n_in, 2 * d + 2)  # delta mean, delta log-std, reward, termination logit
        self.register_buffer("z_mean", torch.zeros(d))
        self.register_buffer("z_std", torch.ones(d))
        self.register_buffer("dz_std", torch.ones(d))

    def set_stats(self, z_mean, z_std, dz_std) -> None:
        for name, value in (("z_mean", z_mean), ("z_std", z_std), ("dz_std", dz_std)):
            getattr(self, name).copy_(torch.as_tensor(value, dtype=torch.float32).clamp_min(1e-6)
                                      if name != "z_mean" else torch.as_tensor(value, dtype=torch.float32))

    def _inputs(self, z: torch.Tensor, a: torch.Tensor, r: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(..., H, D), (..., H, 3), (..., H), (..., H) -> (..., H * (D + 4)); padded steps are zeros."""
        zn = (z - self.z_mean) / self.z_std
        x = torch.cat([zn, a, (r / self.config.reward_scale).unsqueeze(-1)], dim=-1) * mask.unsqueeze(-1)
        return x.flatten(-2)

    def members(self, z, a, r, mask) -> dict[str, torch.Tensor]:
        """Every member's prediction for windows shared by all ((B, H, ...) inputs) or one batch per member
        ((E, B, H, ...)): `z` next latent mean (E, B, D), `log_std` of its change, `reward` (E, B), `term` logit."""
        x = self._inputs(z, a, r, mask)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.config.ensemble, -1, -1)
        h = self.out(self.trunk(x))
        d = int(self.config.latent_dim)
        delta, log_std = h[..., :d], h[..., d:2 * d]
        log_std = log_std.clamp(self.config.min_log_std, self.config.max_log_std)
        last = z[..., -1, :] if z.dim() == 4 else z[:, -1, :].unsqueeze(0)
        return {"z": last + delta * self.dz_std, "delta": delta, "log_std": log_std,
                "reward": h[..., 2 * d] * self.config.reward_scale, "term": h[..., 2 * d + 1]}

    @torch.no_grad()
    def step(self, z, a, r, mask) -> dict[str, torch.Tensor]:
        """The ensemble's one-step prediction for (B, H, ...) windows: mean next latent (B, D), reward (B),
        termination probability (B), and `uncertainty` (B): the members' disagreement, the standard deviation of
        their predicted latents in units of the latent's own spread, averaged over dimensions."""
        out = self.members(z, a, r, mask)
        e, z_next, reward = out["z"].shape[0], out["z"].mean(0), out["reward"].mean(0)
        # the members' (unbiased) std by hand: torch's std over the leading dim takes a slow CPU path, 0.9 ms for
        # (5, 16, 256) against 34 us, a third of a dream step
        spread = ((out["z"] - z_next).square().sum(0).div(e - 1).sqrt() / self.z_std).mean(dim=-1) if e > 1 else \
            torch.zeros(out["z"].shape[1])
        c = self.config
        if c.latent_clip is not None:  # the dream stays in the data's box (configuration_world says why)
            lo, hi = self.z_mean - c.latent_clip * self.z_std, self.z_mean + c.latent_clip * self.z_std
            z_next = torch.maximum(torch.minimum(z_next, hi), lo)
        if c.reward_min is not None and c.reward_max is not None:
            reward = reward.clamp(c.reward_min, c.reward_max)
        return {"z": z_next, "reward": reward, "term": torch.sigmoid(out["term"]).mean(0), "uncertainty": spread}


__all__ = ["EnsembleLinear", "WorldModel"]
