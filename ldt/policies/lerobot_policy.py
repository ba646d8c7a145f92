"""`lerobot:PATH_OR_ID`: a LeRobot pretrained policy (e.g. ACT from `lerobot-train`) driving ldt's CarRacing.

The policy runs exactly as `lerobot-eval` runs it: the env-side observation of `ldt.env.lerobot_layout` (frame and
telemetry), LeRobot's own `preprocess_observation`, the checkpoint's own pre-processor (its normalisation
stats), `select_action`, its own post-processor, and the action clipped as the plugin's env clips it.
"""

from __future__ import annotations

import contextlib
import copy
import io
import itertools
import json
from pathlib import Path

import numpy as np

from ldt.core.errors import ContractError, LdtError, UsageError
from ldt.policies.base import BehaviourPolicy, PolicySpecError, clip_action
from ldt.data.contracts import folder_hash, read_columns
from ldt.env.factory import car_telemetry
from ldt.hub import resolve_checkpoint
from ldt.env.lerobot_layout import TASK, lerobot_observation
from ldt.core.precision import autocast

IMAGE_KEY, STATE_KEY = "observation.image", "observation.state"
# what ldt's env gives a LeRobot policy (channel-first, as LeRobot's features record images)
PROVIDED = {IMAGE_KEY: (3, 96, 96), STATE_KEY: (7,)}
# beside a pretrained_model that `ldt select-checkpoint` chose: its search and the validation seeds it read
SELECTION = "ldt_selection.json"


def is_lerobot_folder(folder: Path) -> bool:
    """A LeRobot pretrained_model folder (its processors beside config.json), not an ldt checkpoint."""
    return (Path(folder) / "policy_preprocessor.json").is_file() and (Path(folder) / "config.json").is_file()
DETERMINISTIC_TYPES = {"act"}  # ACT predicts its chunk with no sampling at inference (no VAE draw)


class LeRobotCheckpointError(PolicySpecError, ContractError):
    """A missing or unusable LeRobot checkpoint; the message names the folder and the problem."""


def _pretrained_folder(root: Path) -> Path:
    """The folder holding config.json + model.safetensors; a `lerobot-train` output dir means its last checkpoint."""
    last = root / "checkpoints" / "last" / "pretrained_model"
    return last if not (root / "config.json").is_file() and last.is_dir() else root


def _check_features(config, where: Path) -> None:
    """Refuse a policy that needs an input ldt's env cannot give it (another camera, another state size)."""
    for key, feature in config.input_features.items():
        if key not in PROVIDED:
            raise LeRobotCheckpointError(f"{where}: the policy reads {key!r}; ldt's CarRacing gives only "
                                         f"{', '.join(PROVIDED)}")
        if tuple(feature.shape) != PROVIDED[key]:
            raise LeRobotCheckpointError(f"{where}: the policy expects {key} of shape {tuple(feature.shape)}; "
                                         f"ldt's CarRacing gives {PROVIDED[key]}")
    action = config.output_features.get("action")
    if action is None or tuple(action.shape) != (3,):
        raise LeRobotCheckpointError(f"{where}: the policy's action is {getattr(action, 'shape', None)}, "
                                     "not CarRacing's (3,) (steer, gas, brake)")


def _training_seeds(folder: Path) -> list[int]:
    """Env seeds of the ldt dataset the policy was trained on, when its train_config.json names a local folder."""
    path = folder / "train_config.json"
    try:
        root = json.loads(path.read_text()).get("dataset", {}).get("root")
    except (OSError, ValueError):
        return []
    if not root or not (Path(root) / "meta" / "info.json").is_file():
        return []

    try:
        return sorted({int(s) for s in np.unique(read_columns(root, ["seed"])["seed"])})
    except (LdtError, KeyError):  # not an ldt dataset (no seed column): nothing to check against
        return []


def _selection(folder: Path) -> dict:
    path = folder / SELECTION
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except ValueError as err:
        raise LeRobotCheckpointError(f"{path}: corrupt ({err}); choose the checkpoint again "
                                     "(ldt select-checkpoint)") from None


class LeRobotPolicy(BehaviourPolicy):
    """A LeRobot `PreTrainedPolicy` with its pre/post-processors, one episode per instance.

    `ldt.cli.eval` runs episodes side by side with a copy per slot; a copy shares the weights (`__deepcopy__`)
    and owns the policy's episode state (ACT's action queue). A policy that samples (not in DETERMINISTIC_TYPES)
    draws from torch's global RNG, seeded per episode, so its episodes run one at a time (`uses_global_rng`).
    """

    def __init__(self, model, preprocessor, postprocessor, spec: str, record: dict, precision: str = "fp32"):
        self.model, self.preprocessor, self.postprocessor = model, preprocessor, postprocessor
        self.spec, self.record, self.precision = spec, record, precision
        self.config = model.config
        self.policy_type = str(self.config.type)
        self.stochastic = self.policy_type not in DETERMINISTIC_TYPES
        self.uses_global_rng = self.stochastic
        self.needs_state = STATE_KEY in self.config.input_features

    def describe(self) -> dict:
        return {"spec": self.spec, "type": type(self).__name__, "lerobot_policy_type": self.policy_type,
                "checkpoint": dict(self.record), "input_features": sorted(self.config.input_features),
                "stochastic": self.stochastic}

    def __deepcopy__(self, memo):
        shared = {id(t): t for t in itertools.chain(self.model.parameters(), self.model.buffers())}
        clone = copy.copy(self)
        clone.model = copy.deepcopy(self.model, {**memo, **shared})
        clone.model.reset()
        return clone

    def reset(self, env, seed: int) -> None:
        import torch

        super().reset(env, seed)
        if self.uses_global_rng:
            torch.manual_seed(seed)
        self.model.reset()

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation

        if self.needs_state and env is None:
            raise UsageError(f"{self.spec}: this policy reads observation.state; act() needs the env to read the "
                             "car's telemetry (ldt.load_policy: policy.reset(env=env))")
        state = car_telemetry(env) if env is not None else np.zeros(7, np.float32)
        batch = preprocess_observation(lerobot_observation(np.asarray(obs)[None], state[None]))
        batch["task"] = [TASK]
        with torch.inference_mode(), autocast(self.precision, "cpu"):
            action = self.postprocessor(self.model.select_action(self.preprocessor(batch)))
        return clip_action(action.float().cpu().numpy()[0])


def load_lerobot_policy(path_or_id: str, precision: str = "auto", target_return: float | None = None,
                        encoder: str | None = None, device: str | None = None, **_) -> LeRobotPolicy:
    """A LeRobot pretrained policy folder (or a `lerobot-train` output dir, or a Hub id) on `device` (default cpu)."""

    if target_return is not None:
        raise UsageError(f"--target-return applies to Decision Transformers; lerobot:{path_or_id} is not one")
    if precision not in ("auto", "fp32", "bf16"):
        raise UsageError(f"--precision: expected auto, fp32 or bf16, got {precision!r}")
    try:
        resolved = resolve_checkpoint(path_or_id)
    except LdtError as err:
        raise LeRobotCheckpointError(f"lerobot checkpoint {path_or_id}: {err}") from None
    folder = _pretrained_folder(Path(resolved.root))
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        if not (folder / name).is_file():
            raise LeRobotCheckpointError(f"{folder}: no {name}; not a LeRobot pretrained policy "
                                         "(lerobot-train writes OUTPUT/checkpoints/last/pretrained_model)")
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies import get_policy_class, make_pre_post_processors

    try:
        config = PreTrainedConfig.from_pretrained(str(folder))
    except Exception as err:  # draccus/json errors of a corrupt or foreign config.json
        raise LeRobotCheckpointError(f"{folder / 'config.json'}: not a LeRobot policy config "
                                     f"({type(err).__name__}: {err})") from None
    config.device, config.pretrained_path = device or "cpu", folder
    _check_features(config, folder)
    with contextlib.redirect_stdout(io.StringIO()):  # "Loading weights from local directory", per worker
        model = get_policy_class(config.type).from_pretrained(str(folder), config=config)
    model.eval()
    overrides = {"device_processor": {"device": "cpu"}}
    pre, post = make_pre_post_processors(config, pretrained_path=str(folder), preprocessor_overrides=overrides)
    config.train_seeds = _training_seeds(folder)  # ldt.cli.eval refuses test seeds the data was collected on
    config.val_seeds = _selection(folder).get("val_seeds", [])  # ... and those its checkpoint was chosen on
    record = resolved.record(folder_hash(folder))
    return LeRobotPolicy(model, pre, post, spec=f"lerobot:{path_or_id}", record=record,
                         precision="bf16" if precision == "bf16" else "fp32")


__all__ = ["LeRobotPolicy", "load_lerobot_policy", "LeRobotCheckpointError", "SELECTION", "is_lerobot_folder"]
