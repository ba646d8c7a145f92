"""BCConfig: behaviour cloning on the same data, encoder and head as DT, without return conditioning."""

from __future__ import annotations

from dataclasses import dataclass

from ldt.models.dt.configuration_dt import PRESETS, DTConfig  # BC shares DT's presets


@dataclass
class BCConfig(DTConfig):
    """DT's config with `model_type` "bc": a causal transformer over (s, a) tokens, or states only. Every shared knob
    keeps DT's default, so a DT/BC pair trained with the same flags differs only in the return tokens."""

    model_type: str = "bc"
    tokens: str = "state_action"    # "bc" only: "state_action" = (s, a) tokens; "state" = states only
    return_scale: float = 1000.0    # unused by BC; kept so DT/BC configs line up field by field


@dataclass
class BCMLPConfig(BCConfig):
    """`model_type` "bc-mlp": an MLP on the last `context` states, like every other learner's `--context`.

    `window` is only how training batches are cut (each step of a window is one sample) and how many steps the
    evaluator keeps; it does not change what the MLP sees. Checkpoints written before the history had one name
    record it as `stack` (and the window as `context`): `from_dict` reads them.
    """

    model_type: str = "bc-mlp"
    context: int = 1                # the most recent states the MLP sees
    window: int = 20                # steps per training window (DT's default K)

    def __post_init__(self):
        super().__post_init__()
        self.window = max(self.window, self.context)  # a window shorter than the history would pad it with zeros

    @property
    def window_length(self) -> int:
        return self.window

    @classmethod
    def from_dict(cls, data: dict) -> "BCMLPConfig":
        if "stack" in data:  # an older bc-mlp checkpoint: `stack` was the history, `context` the window
            data = {k: v for k, v in data.items() if k != "stack"} | {"context": data["stack"],
                                                                        "window": data.get("context", 20)}
        return super().from_dict(data)


def mlp_presets(presets: dict) -> dict:
    """DT's presets for bc-mlp: their K is the MLP's training window, not its history."""
    return {name: {("window" if k == "context" else k): v for k, v in values.items()} for name, values in presets.items()}


__all__ = ["BCConfig", "BCMLPConfig", "PRESETS", "mlp_presets"]
