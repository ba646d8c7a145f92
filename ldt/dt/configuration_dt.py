"""DTConfig: every Decision Transformer knob (model, training, provenance) with the DT paper's defaults."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class DTConfig:
    """Defaults are Chen et al.'s (gym tasks); presets in PRESETS change numbers only.

    The provenance fields (`dataset`, `encoder`, `transform`, `target_return`, `train_seeds`) are
    filled by `ldt train` from the latent dataset and land in the checkpoint's config.json.
    """

    model_type: str = "dt"
    # --- model
    state_dim: int = 256            # D of the latent dataset (set from the data)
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
    lr: float = 1e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 10_000      # linear warm-up, then constant (as in the DT code)
    grad_clip: float = 0.25
    seed: int = 0
    log_every: int = 100
    save_every: int = 5_000
    policies: list[int] | None = None  # behaviour-policy indices trained on (None: all)
    # --- provenance (config.json contract)
    dataset: dict = field(default_factory=dict)     # {repo_id, revision}
    encoder: dict = field(default_factory=dict)     # {repo_id, hash}
    transform: dict = field(default_factory=dict)   # ObsTransform.to_dict()
    target_return: float = 0.0      # default conditioning at evaluation
    train_seeds: list[int] = field(default_factory=list)


# Preset overrides for `ldt train --preset`; the paper preset is the defaults above. BC uses the
# same presets, so a DT/BC pair at one preset differs only in return conditioning.
PRESETS: dict[str, dict] = {
    # seconds, for tests
    "tiny": {"steps": 200, "batch_size": 16, "warmup_steps": 20, "hidden_size": 32, "n_layer": 1,
             "context": 8, "log_every": 20, "save_every": 100},
    # the paper's model size on one CPU thread (~200 samples/s = ~3 steps/s at batch 64: ~13 min for DT;
    # BC's transformer is ~1.4x faster, bc-mlp ~18x); a short run, so a larger learning rate than the
    # paper's 1e-4 and 10% warm-up
    "cpu": {"steps": 2_500, "batch_size": 64, "warmup_steps": 250, "lr": 3e-4, "log_every": 50,
            "save_every": 500},
    "paper": {},
}
