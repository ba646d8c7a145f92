"""The Decision Transformer: interleaved (R̂, s, a) tokens, a causal GPT, actions read from state tokens.

The pieces BC reuses (action head, transformer block, the token-sequence model) live here too, so
DT and BC differ only in which tokens they see: the comparison isolates return conditioning.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F
from huggingface_hub import PyTorchModelHubMixin

from ldt.models.dt.configuration_dt import DTConfig
from ldt.models.dt.dropout import PackedDropout, dropout
from ldt.core.errors import ConfigError

# CarRacing's own discrete action set (gymnasium car_racing.py: steer ±0.6, gas 0.2, brake 0.8),
# used when action_mode == "discrete": continuous dataset actions map to the nearest of these.
DISCRETE_ACTIONS = torch.tensor([[0.0, 0.0, 0.0], [-0.6, 0.0, 0.0], [0.6, 0.0, 0.0],
                                 [0.0, 0.2, 0.0], [0.0, 0.0, 0.8]])

HUB_KWARGS = dict(library_name="ldt", tags=["decision-transformer", "offline-rl", "carracing", "ldt"],
                  repo_url="https://github.com/ldt-project/ldt")


class ActionHead(nn.Module):
    """Hidden state -> action: tanh-bounded into CarRacing's box, or logits over DISCRETE_ACTIONS."""

    def __init__(self, hidden: int, act_dim: int, mode: str):
        super().__init__()
        if mode not in ("continuous", "discrete"):
            raise ConfigError(f"action_mode must be 'continuous' or 'discrete', got {mode!r}")
        if act_dim != 3:
            raise ConfigError(f"CarRacing actions are (steer, gas, brake): act_dim must be 3, got {act_dim}")
        self.mode = mode
        self.proj = nn.Linear(hidden, act_dim if mode == "continuous" else len(DISCRETE_ACTIONS))
        self.register_buffer("table", DISCRETE_ACTIONS.clone(), persistent=False)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """(B, K, H) -> (B, K, 3) bounded actions, or (B, K, 5) logits."""
        out = self.proj(h)
        if self.mode == "discrete":
            return out
        t = torch.tanh(out)
        # steer in [-1, 1]; gas and brake in [0, 1]
        return torch.cat([t[..., :1], (t[..., 1:] + 1.0) * 0.5], dim=-1)

    def to_action(self, out: torch.Tensor) -> torch.Tensor:
        """Head output -> env action (..., 3)."""
        return self.table[out.argmax(-1)] if self.mode == "discrete" else out

    def loss(self, out: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """MSE (continuous) or cross-entropy (discrete) over the unpadded steps only."""
        m = mask.to(out.dtype)                                                       # (B, K)
        denom = m.sum().clamp_min(1.0)
        if self.mode == "discrete":
            labels = torch.cdist(target.reshape(-1, 3), self.table).argmin(-1)       # (B*K,)
            ce = F.cross_entropy(out.reshape(-1, out.shape[-1]), labels, reduction="none")
            return (ce * m.reshape(-1)).sum() / denom
        se = ((out - target) ** 2).mean(-1)                                          # (B, K)
        return (se * m).sum() / denom


class CausalSelfAttention(nn.Module):
    def __init__(self, hidden: int, n_head: int, dropout: float):
        super().__init__()
        if hidden % n_head:
            raise ConfigError(f"hidden_size {hidden} is not divisible by n_head {n_head}")
        self.n_head, self.dropout = n_head, dropout
        self.qkv = nn.Linear(hidden, 3 * hidden)  # one fused matmul instead of three
        self.proj = nn.Linear(hidden, hidden)
        self.resid_drop = PackedDropout(dropout)

    def _attend(self, q, k, v, mask: torch.Tensor | None) -> torch.Tensor:
        """softmax(q k^T / sqrt(d)) v over (B, nh, T, hd), causal (mask None) or under a (Tq, T) bool mask."""
        if not (self.training and self.dropout > 0):
            if mask is None:
                return F.scaled_dot_product_attention(q, k, v, is_causal=True)
            return F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        # Training with attention dropout: SDPA's CPU path would draw a bernoulli per weight (ldt.models.dt.dropout
        # says why that is slow); the same math, written out, takes the packed mask instead.
        if mask is None:
            tq, t = q.shape[-2], k.shape[-2]
            mask = torch.ones(tq, t, dtype=torch.bool, device=q.device).tril(t - tq)
        att = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(q.shape[-1]))
        att = att.masked_fill(~mask, float("-inf")).softmax(-1)
        return dropout(att, self.dropout, True) @ v

    def forward(self, x: torch.Tensor, qpos: slice | None = None,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """Causal self-attention; with `qpos`, only those positions query (keys and values stay all)."""
        b, t, h = x.shape
        nh, hd = self.n_head, h // self.n_head
        if qpos is None:
            q, k, v = self.qkv(x).view(b, t, 3, nh, hd).unbind(2)                     # 3 x (B, T, nh, hd)
            q, k, v = (z.transpose(1, 2) for z in (q, k, v))                            # (B, nh, T, hd)
            y = self._attend(q, k, v, None)
            return self.resid_drop(self.proj(y.transpose(1, 2).reshape(b, t, h)))       # (B, T, H)
        # queries only where an output is read: a third of the Q matmul, same K / V
        q = F.linear(x[:, qpos], self.qkv.weight[:h], self.qkv.bias[:h])               # (B, Tq, H)
        tq = q.shape[1]
        k, v = F.linear(x, self.qkv.weight[h:], self.qkv.bias[h:]).view(b, t, 2, nh, hd).unbind(2)
        q = q.view(b, tq, nh, hd).transpose(1, 2)                                      # (B, nh, Tq, hd)
        k, v = k.transpose(1, 2), v.transpose(1, 2)                                    # (B, nh, T, hd)
        y = self._attend(q, k, v, mask)
        return self.resid_drop(self.proj(y.transpose(1, 2).reshape(b, tq, h)))         # (B, Tq, H)


class Block(nn.Module):
    """Pre-LayerNorm GPT block (as GPT-2, which the DT paper used)."""

    def __init__(self, hidden: int, n_head: int, dropout: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(hidden)
        self.attn = CausalSelfAttention(hidden, n_head, dropout)
        self.ln2 = nn.LayerNorm(hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, 4 * hidden), nn.GELU(), nn.Linear(4 * hidden, hidden),
                                 PackedDropout(dropout))

    def forward(self, x: torch.Tensor, qpos: slice | None = None,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """(B, T, H) -> (B, T, H); with `qpos` (a slice) -> (B, Tq, H), computed at those positions only."""
        if qpos is None:
            x = x + self.attn(self.ln1(x))
            return x + self.mlp(self.ln2(x))
        x = x[:, qpos] + self.attn(self.ln1(x), qpos, mask)                              # (B, Tq, H)
        return x + self.mlp(self.ln2(x))


class LatentPolicyModel(nn.Module):
    """What the trainer and the latent policy use of every DT/BC model: state normalisation, loss, act.

    Subclasses implement `forward(batch) -> head output (B, K, A)` over a window batch with the keys
    of `ldt.data.windows` (states, actions, returns_to_go, timesteps, mask).
    """

    config: object

    def _init_common(self, state_dim: int, hidden: int, act_dim: int, action_mode: str):
        # recorded in model.safetensors so a checkpoint normalises exactly as in training
        self.register_buffer("state_mean", torch.zeros(state_dim))
        self.register_buffer("state_std", torch.ones(state_dim))
        self.head = ActionHead(hidden, act_dim, action_mode)

    def set_state_stats(self, mean, std) -> None:
        self.state_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.state_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(1e-6))

    def normalized_states(self, states: torch.Tensor) -> torch.Tensor:
        if not self.config.normalize_states:
            return states
        return (states - self.state_mean) / self.state_std

    # ---- the trainer's hooks (ldt.training.offline): a model with extra losses overrides these --------
    forward_kwargs: dict = {}  # passed to the (wrapped) forward in training, e.g. for extra outputs

    def training_batch(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """The batch as the model trains on it (augmentation hook); by default unchanged."""
        return batch

    def compute_loss(self, out, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """(loss to minimise, named parts to log) from forward's output; by default the action loss alone."""
        loss = self.head.loss(out, batch["actions"], batch.get("loss_mask", batch["mask"]))
        return loss, {}

    def loss(self, batch: dict) -> torch.Tensor:
        return self.compute_loss(self(batch, **self.forward_kwargs), batch)[0]

    @torch.no_grad()
    def act(self, batch: dict) -> torch.Tensor:
        """The action for each window's last step: (B, 3)."""
        return self.head.to_action(self(batch)[:, -1])

    @torch.no_grad()
    def act_with_return(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(action (B, 3), the return-to-go (B,) the last step was conditioned on).

        The policy writes that return back into its context. A DT conditions on the running target the
        caller put there; a model that predicts its own conditioning (Reinformer) returns the prediction.
        """
        return self.act(batch), batch["returns_to_go"][:, -1, 0]

    def _init_weights(self, module: nn.Module) -> None:
        # GPT-2 / nanoGPT init, in one place
        if isinstance(module, (nn.Linear, nn.Embedding)):
            nn.init.normal_(module.weight, mean=0.0, std=0.02)
            if isinstance(module, nn.Linear) and module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)


class TokenSequenceModel(LatentPolicyModel):
    """A causal transformer over per-step token groups; `kinds` picks which ones ("return", "state", "action").

    DT uses ("return", "state", "action"); BC the same minus "return". The action is read from each
    step's state token, which the causal mask keeps blind to that step's action.
    """

    kinds: tuple[str, ...] = ("return", "state", "action")

    def _build(self, c) -> None:
        self._init_common(c.state_dim, c.hidden_size, c.act_dim, c.action_mode)
        if "state" not in self.kinds:
            raise ConfigError("a token-sequence policy needs state tokens")
        if c.n_layer < 1:
            raise ConfigError(f"n_layer must be >= 1, got {c.n_layer}")
        self.state_pos = self.kinds.index("state")
        self.embed = nn.ModuleDict()
        dims = {"return": 1, "state": c.state_dim, "action": c.act_dim}
        for kind in self.kinds:
            self.embed[kind] = nn.Linear(dims[kind], c.hidden_size)
        # a learned per-step timestep table replaces GPT's position table (as in the DT paper)
        self.embed_timestep = nn.Embedding(c.max_ep_len, c.hidden_size)
        self.embed_ln = nn.LayerNorm(c.hidden_size)
        self.drop = PackedDropout(c.dropout)
        self.blocks = nn.ModuleList(Block(c.hidden_size, c.n_head, c.dropout) for _ in range(c.n_layer))
        self.ln_f = nn.LayerNorm(c.hidden_size)
        self.apply(self._init_weights)
        # scaled init of residual projections (GPT-2)
        for name, p in self.named_parameters():
            if name.endswith("attn.proj.weight") or name.endswith("mlp.2.weight"):
                nn.init.normal_(p, mean=0.0, std=0.02 / math.sqrt(2 * c.n_layer))

    def embed_tokens(self, batch: dict) -> torch.Tensor:
        """Window batch -> the interleaved token sequence (B, K*n, H), padded steps zeroed."""
        c = self.config
        mask = batch["mask"]
        b, k = mask.shape
        inputs = {"state": self.normalized_states(batch["states"]),
                  "action": batch["actions"],
                  "return": batch["returns_to_go"] / c.return_scale if "return" in self.kinds else None}
        time = self.embed_timestep(batch["timesteps"].clamp(0, c.max_ep_len - 1))          # (B, K, H)
        tokens = torch.stack([self.embed[kind](inputs[kind]) + time for kind in self.kinds], dim=2)  # (B, K, n, H)
        n = len(self.kinds)
        x = self.embed_ln(tokens.reshape(b, k * n, -1))                                    # (B, K*n, H)
        # Padded steps become zero tokens. Causal attention still sees them (keeping the fused
        # is_causal kernel); evaluation left-pads its first K-1 steps identically, so the model is
        # never shown a context it was not trained on.
        keep = mask.repeat_interleave(n, dim=1).unsqueeze(-1).to(x.dtype)                 # (B, K*n, 1)
        return self.drop(x * keep)

    def forward(self, batch: dict) -> torch.Tensor:
        """Window batch -> head output at every step (B, K, 3) (or (B, K, 5) logits)."""
        x = self.embed_tokens(batch)
        k = batch["mask"].shape[1]
        n = len(self.kinds)
        # Only state tokens are read out. Tokens after the last state token influence nothing
        # (causal), so they are dropped; and the last block computes its outputs at the state
        # tokens only. Both give the same numbers as the full computation, for less work.
        x = x[:, : (k - 1) * n + self.state_pos + 1]                                     # (B, T, H)
        qpos, qmask = self._readout(k, x.device)
        for block in self.blocks[:-1]:
            x = block(x)
        x = self.blocks[-1](x, qpos, qmask)                                                # (B, K, H)
        return self.head(self.ln_f(x))

    def reference_forward(self, batch: dict) -> torch.Tensor:
        """The same output computed the plain way (every token through every block), for checks."""
        x = self.embed_tokens(batch)
        b, k = batch["mask"].shape
        for block in self.blocks:
            x = block(x)
        x = self.ln_f(x).view(b, k, len(self.kinds), -1)[:, :, self.state_pos]            # (B, K, H)
        return self.head(x)

    def _readout(self, k: int, device) -> tuple[slice, torch.Tensor]:
        """State-token positions (a strided slice: a view, no gather) and which tokens each may
        attend to (K, T) bool, built from K alone so torch.compile sees no data-dependent shapes."""
        n = len(self.kinds)
        t = (k - 1) * n + self.state_pos + 1
        qpos = torch.arange(k, device=device) * n + self.state_pos                        # (K,)
        mask = torch.arange(t, device=device)[None, :] <= qpos[:, None]                    # (K, T)
        return slice(self.state_pos, t, n), mask


class DecisionTransformer(TokenSequenceModel, PyTorchModelHubMixin, **HUB_KWARGS):
    """Return-conditioned policy: `DecisionTransformer(DTConfig(...))`, `.from_pretrained(path_or_id)`."""

    kinds = ("return", "state", "action")

    def __init__(self, config: DTConfig):
        super().__init__()
        if isinstance(config, dict):
            config = DTConfig(**{k: v for k, v in config.items() if k in DTConfig.__dataclass_fields__})
        self.config = config
        self._build(config)


__all__ = ["DecisionTransformer", "TokenSequenceModel", "LatentPolicyModel", "ActionHead", "Block",
           "DISCRETE_ACTIONS", "HUB_KWARGS"]
