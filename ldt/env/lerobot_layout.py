"""ldt's CarRacing in LeRobot's observation layout, shared by the `lerobot_env_ldt` plugin and `lerobot:` policies.

LeRobot's rollout (`lerobot.envs.utils.preprocess_observation`) maps an env's `pixels` to `observation.image`
and `agent_pos` to `observation.state`: the two features of ldt's raw datasets. Both paths that drive a LeRobot
policy in CarRacing, `lerobot-eval` through the plugin and `ldt eval --policy lerobot:CKPT`, build that dict
here, from the same frame and the same `ldt.env.factory.car_telemetry`, and clip actions with the same
`clip_action`, so the same checkpoint on the same seed takes the same actions in both.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ldt.env.factory import (DEFAULT_RENDERER, FPS, FRAME_SHAPE, TELEMETRY_NAMES, Renderer, car_telemetry, clip_action,
                             make_env)

PIXELS, STATE = "pixels", "agent_pos"  # the env keys LeRobot renames to observation.image / observation.state
TASK = "drive the car around the track"  # each step's "task" (lerobot-eval reads the env's task_description)
EPISODE_LENGTH = 1000  # CarRacing-v3's time limit, as in ldt's datasets


def lerobot_observation(frames: np.ndarray, states: np.ndarray) -> dict[str, np.ndarray]:
    """Frames (B, 96, 96, 3) uint8 and telemetry (B, 7) float32 -> the env-side dict LeRobot preprocesses."""
    return {PIXELS: np.asarray(frames, dtype=np.uint8), STATE: np.asarray(states, dtype=np.float32)}


class LeRobotCarRacing(gym.Wrapper):
    """CarRacing with dict observations {pixels, agent_pos}, actions clipped into the box as ldt's policies clip
    them, and `info["is_success"]`: the lap was finished.

    `render()` returns the agent's own 96x96 frame: lerobot-eval records videos by calling it every step, and the
    600x400 window would cost a second full drawing per step.
    """

    task = TASK
    task_description = TASK

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({
            PIXELS: gym.spaces.Box(0, 255, FRAME_SHAPE, dtype=np.uint8),
            STATE: gym.spaces.Box(-np.inf, np.inf, (len(TELEMETRY_NAMES),), dtype=np.float32),
        })
        self.metadata = {**env.metadata, "render_fps": FPS, "render_modes": ["rgb_array"]}
        self._frame = np.zeros(FRAME_SHAPE, np.uint8)

    @property
    def render_mode(self) -> str:
        return "rgb_array"

    def _observation(self, frame: np.ndarray) -> dict[str, np.ndarray]:
        self._frame = frame
        return {PIXELS: frame, STATE: car_telemetry(self.env)}

    def reset(self, *, seed=None, options=None):
        frame, info = self.env.reset(seed=seed, options=options)
        return self._observation(frame), info

    def step(self, action):
        frame, reward, terminated, truncated, info = self.env.step(clip_action(action))
        # LeRobot's pc_success reads is_success; without it a batch's missing key reads as success
        info = {**info, "is_success": bool(info.get("lap_finished", False))}
        return self._observation(frame), reward, terminated, truncated, info

    def render(self) -> np.ndarray:
        return self._frame.copy()


def make_lerobot_env(renderer: Renderer | str = DEFAULT_RENDERER, episode_length: int = EPISODE_LENGTH) -> gym.Env:
    """ldt's env, drawn by `renderer`, with LeRobot's observations."""
    if episode_length <= 0:
        raise ValueError(f"episode_length must be positive, got {episode_length}")
    return LeRobotCarRacing(make_env(renderer, max_episode_steps=episode_length))


__all__ = ["LeRobotCarRacing", "make_lerobot_env", "lerobot_observation", "PIXELS", "STATE", "TASK",
           "EPISODE_LENGTH"]
