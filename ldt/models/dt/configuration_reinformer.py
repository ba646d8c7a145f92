"""ReinformerConfig: DT's knobs, the max-return model's (Zhuang et al. 2024) and Elastic-DT's history search."""

from __future__ import annotations

from dataclasses import dataclass, field

from ldt.models.dt.configuration_dt import PRESETS, DTConfig  # the same presets: a DT/Reinformer pair differs in method only
from ldt.core.errors import ConfigError


@dataclass
class ReinformerConfig(DTConfig):
    """DT's network over (s, R, a) tokens, with a second head that predicts the in-distribution maximum
    return-to-go from each state token by expectile regression; at evaluation the policy conditions on that
    prediction at every step, so no target return is chosen.

    Args:
        expectile: tau of the return head's expectile loss (tau -> 1: the maximum return the data reaches
            from a state; the paper's 0.99).
        return_loss_weight: weight of the expectile loss beside the action loss (returns in units of
            `return_scale`, as the return tokens see them).
        history_dropout: training only: the probability that a window keeps only its last L steps (L uniform
            in 1..K, the earlier ones masked as left padding), so the shorter histories that `eval_contexts`
            tries are in the training distribution (Elastic DT).
        eval_contexts: Elastic-DT-style history-length search: at each evaluation step the model predicts the
            max return from each of these history lengths and acts from the one that predicts the highest.
            Empty: always the full context K.
    """

    model_type: str = "reinformer"
    expectile: float = 0.99
    return_loss_weight: float = 1.0
    history_dropout: float = 0.0
    eval_contexts: list[int] = field(default_factory=list)

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 < self.expectile < 1.0:
            raise ConfigError(f"expectile must be in (0, 1), got {self.expectile}")
        if self.return_loss_weight < 0:
            raise ConfigError(f"return_loss_weight must be >= 0, got {self.return_loss_weight}")
        if not 0.0 <= self.history_dropout <= 1.0:
            raise ConfigError(f"history_dropout must be in [0, 1], got {self.history_dropout}")
        bad = [k for k in self.eval_contexts if not 1 <= int(k) <= self.context]
        if bad:
            raise ConfigError(f"eval_contexts must lie in 1..context ({self.context}), got {bad}")


__all__ = ["ReinformerConfig", "PRESETS"]
