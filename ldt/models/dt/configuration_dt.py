"""DTConfig: every Decision Transformer knob (model, training, provenance) with the DT paper's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from ldt.core.errors import ConfigError


@dataclass
class DTConfig:
    """Defaults are Chen et al.'s (gym tasks); presets in PRESETS change numbers only.

    The provenance fields (`dataset`, `encoder`, `transform`, `target_return`, `train_seeds`) are
    filled by `ldt train` from the latent dataset and land in the checkpoint's config.json.
    """

    model_type: str = "dt"
    # --- model
    state_dim: int = 256            # the model's per-step input: D of the latent dataset, + 7 with use_state
    # the car's telemetry (observation.state, 7 floats) appended to each latent (`--use-state`); off by
    # default: the paper's latent-only input. Normalised with the latents (state_mean/state_std hold D + 7)
    use_state: bool = False
    act_dim: int = 3                # steer, gas, brake
    context: int = 20               # K: steps per window
    hidden_size: int = 128
    n_layer: int = 3
    n_head: int = 1
    dropout: float = 0.1
    max_ep_len: int = 1024          # size of the timestep table; CarRacing's limit is 1000 steps
    return_scale: float = 1000.0    # returns-to-go are divided by this before the embedding
    action_mode: str = "continuous"  # "continuous": tanh-bounded + MSE; "discrete": 5 CarRacing actions + CE
    normalize_states: bool = True   # standardise latents with the training data's mean/std (buffers)
    # --- training
    steps: int = 100_000
    batch_size: int = 64
    epochs: float | None = None     # if set, steps = ceil(epochs * frames / batch_size): passes over the frames
    lr: float = 1e-4
    weight_decay: float = 1e-4
    # linear warm-up, then constant (as in the DT code). The warm-up is `warmup_fraction` of `steps`
    # (the DT paper's 10k of 100k) unless `warmup_steps` is given, and never longer than the run, so a
    # short run trains from its first steps. `ldt train` resolves it and records the number used.
    warmup_steps: int | None = None
    warmup_fraction: float = 0.1
    grad_clip: float = 0.25
    precision: str = "fp32"         # compute precision used ("fp32" or "bf16" autocast); weights stay float32
    seed: int = 0
    log_every: int = 100
    save_every: int = 5_000
    snapshots: int = 0              # log-spaced checkpoint copies kept in snapshots/ (ldt.training.snapshots), 0: none
    policies: list[int] | None = None  # behaviour-policy indices trained on (None: all)
    # --- provenance (config.json contract)
    dataset: dict = field(default_factory=dict)     # {repo_id, revision}
    encoder: dict = field(default_factory=dict)     # {repo_id, hash}
    transform: dict = field(default_factory=dict)   # ObsTransform.to_dict()
    target_return: float = 0.0      # default conditioning at evaluation
    train_seeds: list[int] = field(default_factory=list)
    rtg_column: str = "return_to_go"  # the dataset column the return tokens read (e.g. a relabelled one)
    # env seeds a target return was chosen on (`--select-target`); `ldt eval` refuses to test on them
    val_seeds: list[int] = field(default_factory=list)
    target_search: dict = field(default_factory=dict)  # {candidates, means, episodes} of that choice
    checkpoint_search: dict = field(default_factory=dict)  # `ldt select-checkpoint`: {steps, means, chosen_step}

    @property
    def window_length(self) -> int:
        """Steps per training window and per evaluation context: K, the history the model sees."""
        return self.context

    @classmethod
    def from_dict(cls, data: dict) -> "DTConfig":
        """A config from a config.json's dict (keys this class does not know, e.g. a newer ldt's, are left out)."""
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})

    def __post_init__(self):
        if self.warmup_steps is not None and self.warmup_steps < 0:
            raise ConfigError(f"warmup_steps must be >= 0, got {self.warmup_steps}")
        if not 0.0 <= self.warmup_fraction <= 1.0:
            raise ConfigError(f"warmup_fraction must be in [0, 1], got {self.warmup_fraction}")
        if self.epochs is not None and self.epochs <= 0:
            raise ConfigError(f"epochs must be positive, got {self.epochs}")
        if self.steps < 1 or self.batch_size < 1 or self.context < 1:
            raise ConfigError(f"steps, batch_size and context must be >= 1, got {self.steps}, "
                             f"{self.batch_size}, {self.context}")
        if self.precision not in ("fp32", "bf16"):
            raise ConfigError(f"precision must be 'fp32' or 'bf16' once resolved, got {self.precision!r}")

    def resolved_warmup(self) -> int:
        """The warm-up length in steps: explicit, or a fraction of the run; at most the run; at least 1."""
        n = self.warmup_steps if self.warmup_steps is not None else math.ceil(self.warmup_fraction * self.steps)
        return max(1, min(int(n), self.steps))


# Preset overrides for `ldt train --preset`; the paper preset is the defaults above. BC uses the
# same presets, so a DT/BC pair at one preset differs only in return conditioning.
PRESETS: dict[str, dict] = {
    # seconds, for tests
    "tiny": {"steps": 200, "batch_size": 16, "hidden_size": 32, "n_layer": 1,
             "context": 8, "log_every": 20, "save_every": 100},
    # the paper's model size on one CPU thread (~200 samples/s = ~3 steps/s at batch 64: ~13 min for DT;
    # BC's transformer is ~1.4x faster, bc-mlp ~18x); a short run, so a larger learning rate than the
    # paper's 1e-4 (warm-up: the default 10%)
    "cpu": {"steps": 2_500, "batch_size": 64, "lr": 3e-4, "log_every": 50,
            "save_every": 500},
    "paper": {},
}
