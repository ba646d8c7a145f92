"""A d3rlpy algorithm as an ldt latent model: built from a PeerConfig, saved as d3rlpy's own file, acting on windows.

`PeerModel` is what `ldt.models.registry` registers for iql / cql / td3bc / d3rlpy-dt / mopo: `from_pretrained(folder)` and
`act(batch)` are the two calls `ldt.policies.latent_policy` makes, so `ldt eval --policy DIR` drives a peer
through the same online encoder, the same K-step context and the same seeds as ldt's DT and BC.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from ldt.data.contracts import ContractError
from ldt.models.peers.configuration_peers import PEER_TYPES, PeerConfig
from ldt.core.thirdparty import quiet_d3rlpy  # noqa: F401  (re-exported: the peers import d3rlpy through it)

WEIGHTS = "model.d3"   # d3rlpy's own format (`algo.save` / `d3rlpy.load_learnable`): networks, optimisers, scalers
SAFETENSORS = "model.safetensors"  # the networks alone, what evaluation loads (no pickle is read to drive)
MAX_TIMESTEP = 1024    # d3rlpy-dt's timestep table; CarRacing's limit is 1000 steps (d3rlpy counts from 1)


def make_algo(config: PeerConfig):
    """The d3rlpy algorithm (not yet built) for a config, with ldt's latent normalisation and action box."""
    quiet_d3rlpy()
    from d3rlpy.algos import CQLConfig, DecisionTransformerConfig, IQLConfig, SACConfig, TD3PlusBCConfig
    from d3rlpy.models import VectorEncoderFactory
    from d3rlpy.optimizers import AdamWFactory, WarmupSchedulerFactory
    from d3rlpy.preprocessing import MinMaxActionScaler, MultiplyRewardScaler, StandardObservationScaler

    if not config.state_mean or not config.state_std:
        raise ContractError("peer config records no latent normalisation (state_mean / state_std)")
    # a stack of K latents is normalised latent by latent: the per-dimension stats repeated K times
    reps = config.obs_dim // config.state_dim
    scalers = dict(
        observation_scaler=StandardObservationScaler(mean=np.tile(np.asarray(config.state_mean, np.float32), reps),
                                                     std=np.tile(np.asarray(config.state_std, np.float32), reps)),
        # tanh policies act in [-1, 1]; the scaler maps that onto steer [-1, 1], gas and brake [0, 1]
        action_scaler=MinMaxActionScaler(minimum=np.asarray(config.action_low, np.float32),
                                         maximum=np.asarray(config.action_high, np.float32)),
        reward_scaler=MultiplyRewardScaler(multiplier=float(config.reward_scale)),
    )
    mlp = VectorEncoderFactory(hidden_units=[config.hidden_size] * config.n_layer)
    t = config.model_type
    if t == "mopo":  # MOPO's actor-critic; its model rollouts are ldt.training.mopo's
        t = "td3bc" if config.base == "td3bc" else "sac"
    if t == "sac":
        return SACConfig(**scalers, actor_learning_rate=config.lr, critic_learning_rate=config.lr,
                         temp_learning_rate=config.lr, actor_encoder_factory=mlp, critic_encoder_factory=mlp,
                         batch_size=config.batch_size, gamma=config.gamma, tau=config.tau).create(device="cpu:0")
    if t == "iql":
        return IQLConfig(**scalers, actor_learning_rate=config.lr, critic_learning_rate=config.lr,
                         actor_encoder_factory=mlp, critic_encoder_factory=mlp, value_encoder_factory=mlp,
                         batch_size=config.batch_size, gamma=config.gamma, tau=config.tau,
                         expectile=config.expectile, weight_temp=config.weight_temp).create(device="cpu:0")
    if t == "cql":
        # fixed conservative weight (alpha_learning_rate 0): CORL's and d3rlpy's locomotion setting
        return CQLConfig(**scalers, actor_learning_rate=config.lr / 3, critic_learning_rate=config.lr,
                         temp_learning_rate=config.lr / 3, alpha_learning_rate=0.0,
                         actor_encoder_factory=mlp, critic_encoder_factory=mlp, batch_size=config.batch_size,
                         gamma=config.gamma, tau=config.tau,
                         conservative_weight=config.conservative_weight).create(device="cpu:0")
    if t == "td3bc":
        return TD3PlusBCConfig(**scalers, actor_learning_rate=config.lr, critic_learning_rate=config.lr,
                               actor_encoder_factory=mlp, critic_encoder_factory=mlp,
                               batch_size=config.batch_size, gamma=config.gamma, tau=config.tau,
                               alpha=config.alpha).create(device="cpu:0")
    if t == "d3rlpy-dt":
        sched = WarmupSchedulerFactory(warmup_steps=max(1, config.warmup_steps))
        optim = AdamWFactory(weight_decay=config.weight_decay, clip_grad_norm=config.grad_clip,
                             lr_scheduler_factory=sched)
        return DecisionTransformerConfig(
            **scalers, context_size=config.context, max_timestep=MAX_TIMESTEP, batch_size=config.batch_size,
            learning_rate=config.lr, optim_factory=optim,
            encoder_factory=VectorEncoderFactory(hidden_units=[config.hidden_size], exclude_last_activation=True),
            num_heads=config.n_head, num_layers=config.n_layer, attn_dropout=config.dropout,
            resid_dropout=config.dropout, embed_dropout=config.dropout, activation_type="gelu",
        ).create(device="cpu:0")
    raise ContractError(f"unknown peer type {t!r}; choose from {', '.join(PEER_TYPES)}")


def load_algo(path: Path):
    """d3rlpy's saved learnable at `path` (quietly: d3rlpy logs every load)."""
    d3rlpy = quiet_d3rlpy()
    with contextlib.redirect_stdout(io.StringIO()):
        return d3rlpy.load_learnable(str(path), device="cpu:0")


class PeerModel(nn.Module):
    """A trained d3rlpy algorithm behind ldt's latent-model interface (`config`, `act(batch)`)."""

    def __init__(self, config: PeerConfig, algo):
        super().__init__()
        self.config, self.algo = config, algo
        # the policy's torch modules as submodules, so `.parameters()` / `.eval()` see real weights
        modules = algo.impl.modules
        self.networks = nn.ModuleDict({k: v for k, v in vars(modules).items() if isinstance(v, nn.Module)})

    # ---- the two calls of ldt.policies.latent_policy -------------------------------------------
    @classmethod
    def from_pretrained(cls, folder: str | Path, strict: bool = True, **_) -> "PeerModel":
        """Rebuild the algorithm from config.json (its normalisation, action box, reward scale and sizes)
        and load the networks from model.safetensors: nothing pickled is read to evaluate a peer."""
        from safetensors.torch import load_file

        folder = Path(folder)
        config = read_config(folder)
        weights = folder / SAFETENSORS
        if not weights.is_file():
            raise ContractError(f"{folder}: no {SAFETENSORS}; not a complete peer checkpoint")
        algo = make_algo(config)
        algo.create_impl((config.obs_dim,), config.act_dim)
        model = cls(config, algo)
        model.networks.load_state_dict(load_file(str(weights)), strict=strict)
        return model

    def save_networks(self, path: Path) -> None:
        """The networks' weights as safetensors (copies: d3rlpy's target networks may share storage)."""
        from safetensors.torch import save_file

        save_file({k: v.detach().clone().contiguous() for k, v in self.networks.state_dict().items()}, str(path))

    @torch.no_grad()
    def act(self, batch: dict) -> torch.Tensor:
        """Actions (B, 3) for windows `batch` (ldt.data.windows' keys, oldest first, last step = now)."""
        states = batch["states"].float().cpu().numpy()                                 # (B, K, D)
        if self.config.model_type != "d3rlpy-dt":
            k = int(self.config.context)
            if states.shape[1] < k:
                raise ContractError(f"{self.config.model_type} was trained on {k} stacked latents; the window "
                                    f"holds {states.shape[1]}")
            # the last K latents oldest first, steps before the episode's start zeroed: the training stack
            mask = batch["mask"].cpu().numpy() if "mask" in batch else np.ones(states.shape[:2], bool)
            window = states[:, -k:] * mask[:, -k:, None]
            obs = window.reshape(len(window), -1)                                       # (B, K * D)
            return torch.from_numpy(np.asarray(self.algo.predict(obs), np.float32))      # (B, 3)
        from d3rlpy.algos import TransformerInput

        out = []
        masks = batch["mask"].cpu().numpy()                                              # (B, K)
        for b in range(states.shape[0]):
            m = masks[b]
            # only the unpadded steps: d3rlpy pads on its own; its timesteps count from 1
            inpt = TransformerInput(
                observations=states[b][m],                                               # (T, D)
                actions=batch["actions"][b].float().cpu().numpy()[m],                    # (T, 3)
                rewards=np.zeros((int(m.sum()), 1), np.float32),                         # unused by DT
                returns_to_go=batch["returns_to_go"][b].float().cpu().numpy()[m],        # (T, 1)
                timesteps=np.minimum(batch["timesteps"][b].cpu().numpy()[m] + 1, MAX_TIMESTEP - 1),
            )
            out.append(np.asarray(self.algo.predict(inpt), np.float32).reshape(3))
        return torch.from_numpy(np.stack(out))                                           # (B, 3)

    def forward(self, batch: dict) -> torch.Tensor:
        return self.act(batch)


def read_config(folder: Path) -> PeerConfig:
    path = Path(folder) / "config.json"
    if not path.is_file():
        raise ContractError(f"{folder}: no config.json; not an ldt checkpoint")
    from ldt.core.checked_reads import read_json
    from ldt.core.config_types import check_config_types

    values = read_json(path)  # a corrupt or mistyped file: one line naming it (ldt.core.runs)
    check_config_types(values, PeerConfig, path)
    known = PeerConfig.__dataclass_fields__
    return PeerConfig(**{k: v for k, v in values.items() if k in known})


def write_config(folder: Path, config: PeerConfig) -> None:
    from ldt.core.runs import atomic_write_text

    atomic_write_text(Path(folder) / "config.json", json.dumps(asdict(config), indent=2) + "\n")


__all__ = ["PeerModel", "make_algo", "load_algo", "quiet_d3rlpy", "read_config", "write_config", "WEIGHTS",
           "SAFETENSORS"]
