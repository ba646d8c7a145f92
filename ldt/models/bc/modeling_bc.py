"""Behaviour cloning models: DT's transformer without return tokens, and an MLP on the current state(s)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin

from ldt.models.bc.configuration_bc import BCConfig, BCMLPConfig
from ldt.models.dt.dropout import PackedDropout
from ldt.models.dt.modeling_dt import HUB_KWARGS, LatentPolicyModel, TokenSequenceModel
from ldt.core.errors import ConfigError


def _as_config(config, config_cls=BCConfig) -> BCConfig:
    """The config a model is built from: given, or read from a config.json's dict (older names upgraded)."""
    return config_cls.from_dict(config) if isinstance(config, dict) else config


class BCTransformer(TokenSequenceModel, PyTorchModelHubMixin, **HUB_KWARGS):
    """`model_type` "bc": the DT architecture over (s, a) (or s-only) tokens; no return-to-go input."""

    def __init__(self, config: BCConfig):
        super().__init__()
        config = _as_config(config)
        if config.tokens not in ("state_action", "state"):
            raise ConfigError(f"BC tokens must be 'state_action' or 'state', got {config.tokens!r}")
        # an instance attribute: the token kinds depend on the config, not the class
        self.kinds = ("state", "action") if config.tokens == "state_action" else ("state",)
        self.config = config
        self._build(config)


class BCMLP(LatentPolicyModel, PyTorchModelHubMixin, **HUB_KWARGS):
    """`model_type` "bc-mlp": an MLP from the last `context` states to the action, at every window step."""

    def __init__(self, config: BCMLPConfig):
        super().__init__()
        config = _as_config(config, BCMLPConfig)
        self.config = config
        c = config
        self._init_common(c.state_dim, c.hidden_size, c.act_dim, c.action_mode)
        layers, width = [], c.state_dim * c.context
        for _ in range(max(1, c.n_layer)):
            layers += [nn.Linear(width, c.hidden_size), nn.GELU(), PackedDropout(c.dropout)]
            width = c.hidden_size
        self.mlp = nn.Sequential(*layers)
        self.apply(self._init_weights)

    def forward(self, batch: dict) -> torch.Tensor:
        mask = batch["mask"]
        s = self.normalized_states(batch["states"]) * mask.unsqueeze(-1).to(batch["states"].dtype)  # (B, K, D)
        n = self.config.context
        if n > 1:
            # each step sees itself and the n-1 steps before it (zeros before the window / episode)
            s = F.pad(s, (0, 0, n - 1, 0))                                           # (B, K+n-1, D)
            s = s.unfold(1, n, 1)                                                    # (B, K, D, n)
            s = s.transpose(-1, -2).flatten(-2)                                      # (B, K, n*D)
        return self.head(self.mlp(s))


def bc_model_class(model_type: str):
    return {"bc": BCTransformer, "bc-mlp": BCMLP}[model_type]


__all__ = ["BCTransformer", "BCMLP", "bc_model_class"]
