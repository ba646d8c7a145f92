"""PeerConfig: every knob of the d3rlpy offline-RL peers (IQL, CQL, TD3+BC, d3rlpy's DT, MOPO) and their presets."""

from __future__ import annotations

from dataclasses import dataclass, field
from ldt.core.errors import ConfigError

PEER_TYPES = ("iql", "cql", "td3bc", "d3rlpy-dt", "mopo")
Q_LEARNING = ("iql", "cql", "td3bc", "mopo")  # MLP actor and critics on a stack of the last `context` latents
MOPO_BASES = ("sac", "td3bc")  # the actor-critic MOPO's penalised rollouts feed: MOPO's own SAC, or TD3+BC
# mopo's own knobs (PeerConfig fields the other peers leave at their defaults and never read)
MOPO_FIELDS = ("base", "rollouts", "rollout_horizon", "rollout_every", "retain", "real_ratio", "uncertainty_penalty")


@dataclass
class PeerConfig:
    """A d3rlpy algorithm trained on a latent dataset; the fields land in the checkpoint's config.json.

    Args:
        model_type: "iql", "cql", "td3bc" (Q-learning, MLP actor and critics on the last `context` latents,
            stacked oldest first into one K x D vector, zeros before the episode's start, as d3rlpy's
            FrameStackTransitionPicker and ldt's evaluation windows both pad) or "d3rlpy-dt" (d3rlpy's own
            Decision Transformer over the last `context` steps), or "mopo" (Yu et al. 2020: an actor-critic,
            `base`, on real transitions and short rollouts of its own policy in an `ldt train-world-model`
            checkpoint, their rewards penalised by the ensemble's disagreement; ldt.training.mopo).
        state_dim: latent dimension D (set from the dataset).
        context: steps the policy sees (K); 1 (the current latent only) by default for the Q-learning methods,
            20 for d3rlpy-dt. `ldt train iql --context 20` gives IQL the transformers' history.
        hidden_size, n_layer: MLP width and depth (Q-learning), or transformer width and blocks (DT).
        n_head, dropout: DT only.
        steps, batch_size, lr: gradient steps, mini-batch, learning rate (actor and critic alike).
        warmup_steps, grad_clip, weight_decay: DT only (linear warm-up, clip, AdamW), as ldt's DT.
        gamma, tau: discount and target-network rate (Q-learning).
        expectile, weight_temp: IQL's value expectile and advantage temperature (Kostrikov et al.).
        conservative_weight: CQL's alpha (fixed; no Lagrange tuning).
        alpha: TD3+BC's BC weight (Fujimoto & Gu).
        reward_scale: rewards are multiplied by this; None: 1000 / (best - worst episode return) for
            Q-learning (IQL's D4RL convention) and 1 / 1000 for the DT (ldt's DT return scale).
        seed: seeds numpy, torch and d3rlpy's sampler (`d3rlpy.seed`).
        log_every, save_every: loss-curve points and resumable saves, in steps.
        snapshots: N log-spaced checkpoint copies (ldt.training.snapshots), for validation curves and selection.
        world_model: mopo: the world model's record {repo_id, revision, hash} (set by the trainer).
        base: mopo's actor-critic: "sac" (MOPO's) or "td3bc" (SAC with TD3+BC's behaviour term instead).
        rollouts, rollout_horizon, rollout_every, retain: mopo: dreams a round, their length, updates between
            rounds, rounds kept in the model buffer (MOPO's h = 5 and a few rounds' retention).
        real_ratio: mopo: the share of each batch drawn from the real data (the rest from the model buffer).
        uncertainty_penalty: mopo's lambda: a dreamt reward becomes r - lambda * std(real rewards) * u, u the
            ensemble's disagreement at that step (the unit `ldt imagine --pessimism` uses).
    The provenance fields (`dataset`, `encoder`, `transform`, `train_seeds`, `state_mean`, `state_std`,
    `target_return`) are filled from the latent dataset by the trainer.
    """

    model_type: str = "iql"
    state_dim: int = 256
    act_dim: int = 3
    context: int = 1
    hidden_size: int = 256
    n_layer: int = 2
    n_head: int = 1
    dropout: float = 0.1
    # --- training
    steps: int = 100_000
    batch_size: int = 256
    lr: float = 3e-4
    warmup_steps: int = 0
    grad_clip: float | None = None
    weight_decay: float = 0.0
    gamma: float = 0.99
    tau: float = 0.005
    expectile: float = 0.7
    weight_temp: float = 3.0
    conservative_weight: float = 5.0
    alpha: float = 2.5
    reward_scale: float | None = None
    seed: int = 0
    log_every: int = 100
    save_every: int = 5_000
    snapshots: int = 0              # log-spaced checkpoint copies kept in snapshots/ (ldt.training.snapshots), 0: none
    policies: list[int] | None = None
    # --- mopo (ldt.training.mopo)
    base: str = "sac"
    rollouts: int = 1_000
    rollout_horizon: int = 5
    rollout_every: int = 1_000
    retain: int = 5
    # MOPO's real share is 0.05 on D4RL; ldt's world model drifts after ~50 dreamt steps and its data holds few
    # failures (docs/results/world_model.md), so by default half of each batch stays real
    real_ratio: float = 0.5
    uncertainty_penalty: float = 1.0
    world_model: dict = field(default_factory=dict)  # {repo_id, revision, hash}
    # --- provenance (config.json contract)
    dataset: dict = field(default_factory=dict)     # {repo_id, revision, top_percent?, episodes}
    encoder: dict = field(default_factory=dict)     # {repo_id, hash}
    transform: dict = field(default_factory=dict)   # ObsTransform.to_dict()
    target_return: float = 0.0                      # d3rlpy-dt's default conditioning at evaluation
    train_seeds: list[int] = field(default_factory=list)
    state_mean: list[float] = field(default_factory=list)  # the latent normalisation d3rlpy applies
    state_std: list[float] = field(default_factory=list)
    action_low: list[float] = field(default_factory=lambda: [-1.0, 0.0, 0.0])   # CarRacing's box
    action_high: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    d3rlpy_version: str = ""
    weights_sha256: str = ""                        # of model.d3, so config.json's hash pins the weights
    val_seeds: list[int] = field(default_factory=list)     # `ldt select-checkpoint`'s seeds: eval refuses them
    checkpoint_search: dict = field(default_factory=dict)  # {steps, means, chosen_step, rising, settings}

    @property
    def window_length(self) -> int:
        """Steps the evaluator keeps per episode: the history K, as for every latent policy."""
        return self.context

    @property
    def obs_dim(self) -> int:
        """Width of one observation d3rlpy sees: K stacked latents for Q-learning, one latent for its DT."""
        return self.state_dim * (self.context if self.model_type in Q_LEARNING else 1)

    def __post_init__(self):
        if self.model_type not in PEER_TYPES:
            raise ConfigError(f"model_type must be one of {PEER_TYPES}, got {self.model_type!r}")
        for name in ("steps", "batch_size", "hidden_size", "n_layer", "context", "log_every", "save_every"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.expectile < 1.0:
            raise ConfigError(f"expectile must be in (0, 1), got {self.expectile}")
        if self.lr <= 0:
            raise ConfigError(f"lr must be positive, got {self.lr}")
        if self.model_type == "mopo":
            self._check_mopo()

    def _check_mopo(self) -> None:
        if self.base not in MOPO_BASES:
            raise ConfigError(f"mopo base must be one of {MOPO_BASES}, got {self.base!r}")
        for name in ("rollouts", "rollout_horizon", "rollout_every", "retain"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.real_ratio <= 1.0:
            raise ConfigError(f"real_ratio must be in (0, 1], got {self.real_ratio}")
        if self.uncertainty_penalty < 0:
            raise ConfigError(f"uncertainty_penalty must be >= 0, got {self.uncertainty_penalty}")
        if self.context != 1:  # a dream step gives one latent; a K-stack would need the dreamt history stacked
            raise ConfigError(f"mopo acts on the current latent only (context 1), got context {self.context}")


# Per-type defaults on top of the dataclass's (the algorithms' published settings, d3rlpy's defaults).
TYPE_DEFAULTS: dict[str, dict] = {
    "iql": {},
    "cql": {"lr": 3e-4},
    "td3bc": {},
    "mopo": {},
    # ldt's DT's shape (128-dim, 3 blocks, K = 20, batch 64, AdamW 1e-4 / 1e-4, clip 0.25) for a like-for-like peer
    "d3rlpy-dt": {"context": 20, "hidden_size": 128, "n_layer": 3, "batch_size": 64, "lr": 1e-4,
                  "weight_decay": 1e-4, "grad_clip": 0.25, "warmup_steps": 10_000},
}

# Preset overrides (numbers only). "cpu" matches ldt's DT cpu preset where the knob is shared.
PRESETS: dict[str, dict] = {
    "tiny": {"steps": 30, "batch_size": 16, "hidden_size": 32, "n_layer": 1, "log_every": 10, "save_every": 20,
             "warmup_steps": 5, "rollouts": 16, "rollout_every": 10, "rollout_horizon": 3, "retain": 2},
    "cpu": {"steps": 2_500, "log_every": 50, "save_every": 500, "rollouts": 2_000, "rollout_every": 250},
    "paper": {},
}
DT_PRESETS: dict[str, dict] = {"tiny": {"context": 8}, "cpu": {"warmup_steps": 250, "lr": 3e-4}, "paper": {}}


def preset_values(model_type: str, preset: str) -> dict:
    """Type defaults <- preset numbers, for one model type."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    values = {**TYPE_DEFAULTS[model_type], **PRESETS[preset]}
    if model_type == "d3rlpy-dt":
        values.update(DT_PRESETS[preset])
    else:
        values.pop("warmup_steps", None)
    if model_type != "mopo":  # the rollout knobs are mopo's alone (they would land unused in others' configs)
        for name in MOPO_FIELDS:
            values.pop(name, None)
    return values


__all__ = ["PeerConfig", "PEER_TYPES", "Q_LEARNING", "MOPO_BASES", "MOPO_FIELDS", "PRESETS", "TYPE_DEFAULTS", "preset_values"]
