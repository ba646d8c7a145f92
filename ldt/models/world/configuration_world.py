"""WorldModelConfig: an ensemble predicting the next latent (a Gaussian), the reward and termination from a history."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from ldt.core.errors import ConfigError


@dataclass
class WorldModelConfig:
    model_type: str = "world-model"
    latent_dim: int = 0           # D, set from the dataset
    act_dim: int = 3              # CarRacing's steer, gas, brake
    history: int = 4              # steps of (latent, action, reward) the model reads, the newest last
    hidden_size: int = 256
    n_layer: int = 2
    ensemble: int = 5             # members, each on its own bootstrap of windows; their disagreement is the uncertainty
    horizon: int = 5              # open-loop steps of the multi-step loss (1 = one-step only)
    steps: int = 3000
    batch_size: int = 128         # windows per member per step
    lr: float = 1e-3
    lr_final: float = 1.0         # the learning rate at the last step, as a fraction of lr (cosine); 1 = constant
    weight_decay: float = 1e-5
    reward_weight: float = 1.0
    termination_weight: float = 1.0
    min_log_std: float = -6.0
    max_log_std: float = 1.0
    holdout_fraction: float = 0.1  # whole episodes held out for the report card and the dream's starts
    eval_every: int = 500
    save_every: int = 500
    seed: int = 0
    dataset: dict | None = None    # {repo_id, revision} of the training data
    encoder: dict | None = None    # the latents' encoder, as the dataset records it
    reward_scale: float = 1.0      # set from the data: rewards are learned divided by it
    # the data's box, set from it: a dream's reward stays in [reward_min, reward_max] and each latent dimension
    # within latent_clip of its spreads from its mean (open loop far from the data, an MLP extrapolates without
    # bound: returns of 1e12 within 500 steps); None (a checkpoint older than these) leaves the dream unclamped
    reward_min: float | None = None
    reward_max: float | None = None
    latent_clip: float | None = None
    stop_uncertainty: float | None = None  # set on holdout: a dream ends where the members disagree more
    holdout_episodes: list | None = None   # episode_index of the held-out episodes: where dreams start

    def __post_init__(self):
        if not 0.0 < float(self.lr_final) <= 1.0:
            raise ConfigError(f"world model lr_final must be in (0, 1], got {self.lr_final}")
        for name in ("history", "hidden_size", "n_layer", "ensemble", "horizon", "steps", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"world model {name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "WorldModelConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


# tiny: seconds, for tests; cpu: a 2-core machine (~10 min at 303 episodes); paper: a GPU-sized run
PRESETS: dict[str, dict] = {
    "tiny": dict(hidden_size=32, n_layer=1, ensemble=5, horizon=3, steps=60, batch_size=32, eval_every=30,
                 save_every=30),
    "cpu": dict(hidden_size=256, n_layer=2, ensemble=5, horizon=5, steps=4000, batch_size=128),
    "paper": dict(hidden_size=512, n_layer=3, ensemble=7, horizon=10, steps=30000, batch_size=256, eval_every=2000,
                  save_every=2000),
}


def preset_config(name: str, **overrides) -> WorldModelConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown world-model preset {name!r}; choose from {', '.join(PRESETS)}")
    return replace(WorldModelConfig(**PRESETS[name]), **overrides)


__all__ = ["PRESETS", "WorldModelConfig", "preset_config"]
