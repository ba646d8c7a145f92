"""The training env of `ldt train-policy`: raw CarRacing -> Monitor -> ActionRepeat -> ObsTransform -> frame stack."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from ldt.core.thirdparty import quiet_gym

quiet_gym()  # before stable-baselines3 imports old gym and it prints its banner

from ldt.env.factory import DEFAULT_RENDERER, ObsTransform, Renderer, TransformObservation, make_env
from ldt.models.ppo.config import TrainPolicyConfig


class ActionRepeat(gym.Wrapper):
    """Repeat each action `k` env frames, summing rewards; returns the last frame (RL Zoo FrameSkip)."""

    def __init__(self, env: gym.Env, k: int):
        super().__init__(env)
        self.k = k

    def step(self, action):
        total = 0.0
        for _ in range(self.k):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


def make_training_env(cfg: TrainPolicyConfig, renderer: Renderer = DEFAULT_RENDERER,
                      monitor_dir: str | Path | None = None,
                      resume: bool = False, subproc: bool = False):
    """raw CarRacing -> Monitor (true returns) -> ActionRepeat -> ObsTransform -> VecFrameStack [-> VecNormalize].

    VecNormalize is created fresh here; `--resume` replaces its statistics with the checkpoint's.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack, VecNormalize

    transform = ObsTransform.from_dict(cfg.transform)

    def wrap(env: gym.Env) -> gym.Env:
        if cfg.action_repeat > 1:
            env = ActionRepeat(env, cfg.action_repeat)
        return TransformObservation(env, transform)

    venv = make_vec_env(lambda: make_env(renderer, max_episode_steps=cfg.episode_steps), n_envs=cfg.n_envs,
                        seed=cfg.seed,
                        monitor_dir=None if monitor_dir is None else str(monitor_dir),
                        monitor_kwargs={"override_existing": not resume}, wrapper_class=wrap,
                        vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv)
    venv = VecFrameStack(venv, n_stack=cfg.frame_stack)  # (n_envs, 64, 64, 2): last axis stacks frames
    if cfg.norm_obs or cfg.norm_reward:
        venv = VecNormalize(venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, gamma=cfg.gamma)
    return venv
