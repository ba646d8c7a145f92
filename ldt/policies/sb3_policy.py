"""`ppo:PATH_OR_ID` / `ppo-lstm:PATH_OR_ID`: an `ldt train-policy` checkpoint driving the raw env."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.env.factory import ObsTransform
from ldt.core.errors import ContractError, LdtError
from ldt.policies.base import BehaviourPolicy, PolicySpecError, clip_action
from ldt.core.thirdparty import quiet_gym
from ldt.data.contracts import folder_hash
from ldt.hub import resolve_checkpoint
from ldt.models.ppo.config import check_config

quiet_gym()  # before stable-baselines3 (imported on load) imports old gym and it prints its banner

SB3_CLASSES = {"ppo": "PPO", "ppo-lstm": "RecurrentPPO"}


class SB3CheckpointError(PolicySpecError, ContractError):
    """A missing, corrupt or mismatched SB3 checkpoint; the message names the file."""


class SB3Policy(BehaviourPolicy):
    """Stochastic SB3 actions from raw frames, reproducing the training env's observation pipeline.

    Per decision: ObsTransform (64x64 gray) -> a frame stack (zeros before the first frame, as
    VecFrameStack) -> `model.predict(deterministic=False)`. With action_repeat k the action is held
    for k env frames, as in training. The LSTM state is carried through the episode and cleared by
    `reset`; the gSDE noise matrix is redrawn every `sde_sample_freq` decisions, as during rollouts.
    """

    stochastic = True
    # SB3 samples from torch's process-global RNG (seeded per episode in `reset`): ldt.cli.eval runs such a
    # policy's episodes one at a time, since side-by-side episodes would steal each other's draws
    uses_global_rng = True

    def __init__(self, scheme: str, model, config: dict, repo_id: str, checkpoint_hash: str,
                 record: dict | None = None):
        self.spec = f"{scheme}:{repo_id}"
        # provenance of the checkpoint ({repo_id, revision, hash}, `local` for a folder): what ldt push checks
        self.record = record or {"repo_id": repo_id, "hash": checkpoint_hash}
        self.scheme, self.model, self.config = scheme, model, config
        self.repo_id, self.checkpoint_hash = repo_id, checkpoint_hash
        self.transform = ObsTransform.from_dict(config["transform"])
        self.frame_stack = int(config.get("frame_stack", 2))
        self.action_repeat = int(config.get("action_repeat", 1))
        hp = config.get("hyperparameters", {})
        self.use_sde = bool(getattr(model, "use_sde", False))
        self.sde_sample_freq = int(hp.get("sde_sample_freq", getattr(model, "sde_sample_freq", -1)))
        self.recurrent = scheme == "ppo-lstm"

    @classmethod
    def load(cls, scheme: str, path_or_id: str, device: str = "cpu", **_) -> "SB3Policy":
        if scheme not in SB3_CLASSES:
            raise SB3CheckpointError(f"unknown SB3 scheme {scheme!r}; choose from {', '.join(SB3_CLASSES)}")
        try:
            resolved = resolve_checkpoint(path_or_id)
        except LdtError as err:  # ldt.hub's errors name the folder or Hub id
            raise SB3CheckpointError(f"{scheme} checkpoint {path_or_id}: {err}") from None
        root = Path(resolved.root)
        config_path = root / "config.json"
        if not config_path.is_file():
            raise SB3CheckpointError(f"{config_path}: missing (not an `ldt train-policy` checkpoint)")
        try:
            config = json.loads(config_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise SB3CheckpointError(f"{config_path}: corrupt ({err})") from None

        check_config(config, config_path)  # `"frame_stack": "two"`: one line naming the file and field
        if config.get("algo") != scheme:
            raise SB3CheckpointError(f"{config_path}: holds a {config.get('algo')!r} policy, not {scheme!r}; "
                                     f"use '{config.get('algo')}:{path_or_id}'")
        zip_path = root / config.get("model_file", "model.zip")
        if not zip_path.is_file():
            raise SB3CheckpointError(f"{zip_path}: missing SB3 model file")
        if scheme == "ppo":
            from stable_baselines3 import PPO as Algo
        else:
            from sb3_contrib import RecurrentPPO as Algo
        try:
            model = Algo.load(str(zip_path), device=device)
        except Exception as err:  # zipfile.BadZipFile, EOFError, pickle/torch errors: all mean a bad file
            raise SB3CheckpointError(f"{zip_path}: corrupt SB3 checkpoint ({type(err).__name__}: {err})") from None
        content_hash = folder_hash(root)
        return cls(scheme, model, config, resolved.repo_id, content_hash, record=resolved.record(content_hash))

    def describe(self) -> dict:
        return {"spec": self.spec, "type": type(self).__name__, "algo": self.scheme,
                "sb3_class": SB3_CLASSES[self.scheme], "checkpoint": dict(self.record),
                "preset": self.config.get("preset"), "num_timesteps": self.config.get("num_timesteps"),
                "transform": self.transform.to_dict(), "frame_stack": self.frame_stack,
                "action_repeat": self.action_repeat, "stochastic": True}

    def reset(self, env, seed: int) -> None:
        import torch

        super().reset(env, seed)
        torch.manual_seed(seed)  # SB3 samples actions from torch's global RNG: seeded per episode
        h, w, c = self.transform.shape
        self.stack = np.zeros((h, w, c * self.frame_stack), dtype=np.uint8)  # VecFrameStack's zero start
        self.state = None  # LSTM (h, c); None = zeros
        self.episode_start = True
        self.frames = 0
        self.decisions = 0
        self.action = None

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        if self.frames % self.action_repeat == 0:
            c = self.transform.channels
            self.stack = np.roll(self.stack, -c, axis=-1)  # oldest frame out, channel-last like VecFrameStack
            self.stack[..., -c:] = self.transform(obs)
            if self.use_sde and (self.decisions % self.sde_sample_freq == 0 if self.sde_sample_freq > 0
                                 else self.decisions == 0):  # freq <= 0: SB3 draws once per rollout
                self.model.policy.reset_noise(1)
            if self.recurrent:
                action, self.state = self.model.predict(self.stack[None], state=self.state,
                                                        episode_start=np.array([self.episode_start]),
                                                        deterministic=False)
            else:
                action, _ = self.model.predict(self.stack[None], deterministic=False)
            self.episode_start = False
            self.decisions += 1
            self.action = clip_action(action[0])
        self.frames += 1
        return self.action.copy()
