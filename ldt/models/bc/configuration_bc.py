"""BCConfig: behaviour cloning on the same data, encoder and head as DT, without return conditioning."""

from __future__ import annotations

from dataclasses import dataclass

from ldt.models.dt.configuration_dt import PRESETS, DTConfig  # BC shares DT's presets


@dataclass
class BCConfig(DTConfig):
    """DT's config with `model_type` "bc" (a causal transformer over (s, a) tokens, or states only)
    or "bc-mlp" (an MLP on the last `stack` states). Every shared knob keeps DT's default, so a
    DT/BC pair trained with the same flags differs only in the return tokens."""

    model_type: str = "bc"
    tokens: str = "state_action"    # "bc" only: "state_action" = (s, a) tokens; "state" = states only
    stack: int = 1                  # "bc-mlp" only: how many most recent states the MLP sees
    return_scale: float = 1000.0    # unused by BC; kept so DT/BC configs line up field by field


__all__ = ["BCConfig", "PRESETS"]
