"""`ldt train-policy` settings: the `TrainPolicyConfig` dataclass, its presets, and the run's config.json."""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ldt.env.factory import ObsTransform, Renderer
from ldt.core.errors import ContractError, DataError
from ldt.core.config_types import check_config_types

ALGOS = ("ppo", "ppo-lstm")
MODEL_FILE = "model.zip"  # SB3's own format: weights, optimiser state, timestep counter
VECNORM_FILE = "vecnormalize.pkl"  # only when a preset normalises rewards/observations
CKPT_DIR = "checkpoints"
EPISODES_CSV = "episodes.csv"  # timesteps, return, length of every finished training episode
CURVE_PNG = "learning_curve.png"
CKPT_RE = re.compile(r"model_(\d+)_steps\.zip$")


@dataclass
class TrainPolicyConfig:
    """Every knob of a training run. Defaults are the paper's Table 1 (the `paper` preset)."""

    n_envs: int = 8
    n_steps: int = 512
    batch_size: int = 128
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    learning_rate: float = 1e-4
    use_sde: bool = True
    sde_sample_freq: int = 4
    log_std_init: float = -2.0
    ortho_init: bool = False
    activation_fn: str = "gelu"
    lstm_hidden_size: int = 128  # ppo-lstm only
    enable_critic_lstm: bool = False  # ppo-lstm only
    frame_stack: int = 2
    action_repeat: int = 1  # env frames per policy decision (1 = the paper's setting)
    episode_steps: int | None = None  # training-episode limit in env frames; None = CarRacing's 1000
    norm_obs: bool = False
    norm_reward: bool = False
    transform: dict = field(default_factory=lambda: ObsTransform().to_dict())
    timesteps: int = 4_000_000  # SB3 timesteps = policy decisions summed over envs
    save_every: int = 100_000  # checkpoint period in timesteps
    eval_episodes: int = 5
    eval_max_steps: int | None = None  # None = the env's own 1000-step limit
    time_limit_min: float | None = None  # stop (and save) after this many minutes of training
    seed: int = 0
    torch_threads: int | None = None  # None = torch's default (all cores)


PRESETS: dict[str, TrainPolicyConfig] = {
    "paper": TrainPolicyConfig(),
    # `cpu` (called `quick` before; the name every verb gives its 2-core scale): what learned fastest within ~25 min on 2 shared CPU cores. Compared with `paper`:
    # - action_repeat 2 (RL Zoo's CarRacing FrameSkip, the source of Table 1's numbers): half the
    #   policy/optimiser cost per env frame, and credit assignment over half as many decisions;
    # - 4 envs x 128 steps = 512-sample rollouts (paper: 4096), so the policy updates ~8x as often
    #   in the first minutes; 4 epochs instead of 10 (the optimiser, not the env, dominated on CPU);
    # - lr 3e-4 (SB3's default) instead of 1e-4, since the run is short;
    # - reward normalisation (RL Zoo's CarRacing setting): stabilises the value loss early on;
    #   its running statistics travel with the checkpoint (vecnormalize.pkl) and on --resume;
    # - one torch thread: on 2 cores shared with the env loop (and other jobs) a second OpenMP thread
    #   made each minibatch 4x slower (0.82 s vs 3.25 s measured under load).
    "cpu": TrainPolicyConfig(n_envs=4, n_steps=128, batch_size=128, n_epochs=4, learning_rate=3e-4,
                               action_repeat=2, norm_reward=True, timesteps=40_000, save_every=10_000,
                               eval_episodes=10, torch_threads=1),
}

PRESET_ALIASES = {"quick": "cpu"}  # older preset names: a run or script that names one gets the same config


def preset_config(name: str) -> TrainPolicyConfig:
    return PRESETS[PRESET_ALIASES.get(name, name)]


def write_config(out: Path, algo: str, preset: str, cfg: TrainPolicyConfig, renderer: Renderer, **extra) -> dict:
    config = {
        "model_type": algo,
        "algo": algo,
        "library": "stable-baselines3" if algo == "ppo" else "sb3-contrib",
        "sb3_class": "PPO" if algo == "ppo" else "RecurrentPPO",
        "policy": "CnnLstmPolicy" if algo == "ppo-lstm" else "CnnPolicy",
        "preset": preset,
        "env_id": Renderer.parse(renderer).env_id,
        "renderer": str(Renderer.parse(renderer)),
        "transform": cfg.transform,
        "frame_stack": cfg.frame_stack,
        "action_repeat": cfg.action_repeat,
        "model_file": MODEL_FILE,
        "vecnormalize_file": VECNORM_FILE if (cfg.norm_obs or cfg.norm_reward) else None,
        "hyperparameters": asdict(cfg),
        **extra,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    return config


@dataclass
class _ConfigFile:
    """The typed top-level fields of a train-policy config.json (its `hyperparameters` are a TrainPolicyConfig)."""

    algo: str = "ppo"
    model_file: str = MODEL_FILE
    vecnormalize_file: str | None = None
    frame_stack: int = 2
    action_repeat: int = 1
    transform: dict = field(default_factory=dict)
    hyperparameters: dict = field(default_factory=dict)


def check_config(config: dict, path: Path) -> dict:
    """Refuse a mistyped field of a train-policy config.json (top level or hyperparameters) in one line."""

    if not isinstance(config, dict):
        raise DataError(f"{path}: expected a JSON object, got {type(config).__name__}")
    check_config_types(config, _ConfigFile, path)
    check_config_types(config.get("hyperparameters") or {}, TrainPolicyConfig, f"{path} hyperparameters")
    return config


def read_config(out: Path) -> dict:
    path = out / "config.json"
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        raise ContractError(f"{path}: no config.json (not an ldt train-policy folder)") from None
    except json.JSONDecodeError as err:
        raise ContractError(f"{path}: corrupt config.json ({err})") from None
    return check_config(config, path)
