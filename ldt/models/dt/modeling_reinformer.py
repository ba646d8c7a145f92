"""Reinformer (Zhuang et al., ICML 2024) on DT's network: predict the max in-distribution return, condition on it.

Tokens per step are (s, R, a). The state token reads out R̂_max(s): an expectile (tau -> 1) of the
return-to-go that followed this state in the data; the return token reads out the action. At evaluation
the policy never chooses a target: each step the model predicts R̂_max from the current context and
conditions on it (`act_with_return`). Elastic-DT's history search (Wu et al. 2023) fits here: the same
return head, read from several history lengths, tells which history promises the most.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from huggingface_hub import PyTorchModelHubMixin

from ldt.models.dt.configuration_reinformer import ReinformerConfig
from ldt.models.dt.modeling_dt import HUB_KWARGS, TokenSequenceModel


def expectile_loss(pred: torch.Tensor, target: torch.Tensor, tau: float,
                   mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean asymmetric squared error |tau - 1(u < 0)| u^2, u = target - pred: minimised by the tau-expectile.

    Computed in float32 whatever autocast did to `pred`: the weights' asymmetry matters at tau = 0.99.
    """
    u = target.float() - pred.float()
    weight = torch.abs(tau - (u < 0).float())
    loss = weight * u * u
    if mask is None:
        return loss.mean()
    m = mask.to(loss.dtype)
    return (loss * m).sum() / m.sum().clamp_min(1.0)


class Reinformer(TokenSequenceModel, PyTorchModelHubMixin, **HUB_KWARGS):
    """`model_type` "reinformer": `Reinformer(ReinformerConfig(...))`, `.from_pretrained(path_or_id)`."""

    kinds = ("state", "return", "action")

    def __init__(self, config: ReinformerConfig):
        super().__init__()
        if isinstance(config, dict):
            config = ReinformerConfig(**{k: v for k, v in config.items()
                                         if k in ReinformerConfig.__dataclass_fields__})
        self.config = config
        self._build(config)
        self.return_head = nn.Linear(config.hidden_size, 1)
        self._init_weights(self.return_head)

    forward_kwargs = {"with_returns": True}

    def forward(self, batch: dict, with_returns: bool = False):
        """Window batch -> actions (B, K, 3) read at the return tokens; with `with_returns`, also the
        predicted max return-to-go (B, K) in units of `return_scale`, read at the state tokens."""
        x = self.embed_tokens(batch)                                                       # (B, K*3, H)
        b, k = batch["mask"].shape
        for block in self.blocks:
            x = block(x)
        h = self.ln_f(x).view(b, k, len(self.kinds), -1)                                   # (B, K, 3, H)
        # the return token at t sees s_<=t, R_<=t, a_<t: what the action at t may depend on
        actions = self.head(h[:, :, 1])                                                    # (B, K, 3)
        if not with_returns:
            return actions
        # the state token at t sees nothing of R_t: the prediction does not depend on its own placeholder
        returns = self.return_head(h[:, :, 0]).squeeze(-1)                                 # (B, K)
        return actions, returns

    reference_forward = forward  # no pruned path here: the plain computation is the only one

    # ---- training ----------------------------------------------------------------------------
    def training_batch(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """Elastic-DT augmentation: some windows keep only their last L steps, masked as left padding."""
        p = self.config.history_dropout
        if p <= 0:
            return batch
        mask = batch["mask"]
        b, k = mask.shape
        cut = torch.rand(b, generator=generator) < p                                       # (B,)
        keep = torch.randint(1, k + 1, (b,), generator=generator)                          # (B,) steps kept
        keep = torch.where(cut, keep, torch.full_like(keep, k)).to(mask.device)
        recent = torch.arange(k, device=mask.device)[None, :] >= (k - keep)[:, None]      # (B, K)
        return {**batch, "mask": mask & recent}

    def compute_loss(self, out, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        actions, returns = out
        action_loss = self.head.loss(actions, batch["actions"], batch.get("loss_mask", batch["mask"]))
        target = batch["returns_to_go"][..., 0] / self.config.return_scale                 # (B, K)
        return_loss = expectile_loss(returns, target, self.config.expectile, batch["mask"])
        loss = action_loss + self.config.return_loss_weight * return_loss
        return loss, {"action_loss": float(action_loss.detach()), "return_loss": float(return_loss.detach())}

    # ---- evaluation --------------------------------------------------------------------------
    def _history_masks(self, mask: torch.Tensor) -> torch.Tensor:
        """(C, B, K) masks: the context cut to each history length searched (the full K when none is)."""
        k = mask.shape[1]
        lengths = sorted({int(n) for n in self.config.eval_contexts} | {k}, reverse=True) \
            if self.config.eval_contexts else [k]
        recent = torch.stack([torch.arange(k, device=mask.device) >= k - n for n in lengths])  # (C, K)
        return mask[None] & recent[:, None]                                                # (C, B, K)

    @torch.no_grad()
    def act_with_return(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(action (B, 3), predicted max return-to-go (B,)) for each window's last step.

        Pass 1 predicts R̂_max at the current state from every history length searched; the history with
        the highest prediction is kept (Elastic DT). Pass 2 reads the action with R̂_max in the return slot.
        """
        masks = self._history_masks(batch["mask"])                                         # (C, B, K)
        c, b, k = masks.shape
        tiled = {key: v.expand(c, *v.shape).reshape(c * b, *v.shape[1:]) for key, v in batch.items()
                 if key != "mask"}
        _, returns = self(dict(tiled, mask=masks.reshape(c * b, k)), with_returns=True)    # (C*B, K)
        now = returns[:, -1].reshape(c, b)                                                 # (C, B)
        best = now.argmax(0)                                                               # (B,)
        rows = torch.arange(b, device=best.device)
        rtg_hat = now[best, rows].float() * self.config.return_scale                       # (B,)
        rtg = batch["returns_to_go"].clone()
        rtg[:, -1, 0] = rtg_hat
        chosen = dict(batch, returns_to_go=rtg, mask=masks[best, rows])
        action = self.head.to_action(self(chosen)[:, -1])                                  # (B, 3)
        return action, rtg_hat

    @torch.no_grad()
    def act(self, batch: dict) -> torch.Tensor:
        return self.act_with_return(batch)[0]


__all__ = ["Reinformer", "expectile_loss"]
