"""`--env.type=ldt_carracing`: the EnvConfig LeRobot builds CarRacing from (features, gym kwargs, vector envs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import FreezeAfterEpisodeEnd
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

from ldt.env.factory import FPS, FRAME_SHAPE, STOCK_ENV_ID, TELEMETRY_NAMES, Renderer
from ldt.env.lerobot_layout import EPISODE_LENGTH, PIXELS, STATE, TASK, make_lerobot_env


def _make_frozen(renderer: str, episode_length: int) -> gym.Env:
    # LeRobot sums a batch's rewards up to one step past each env's end; a frozen env replays its last step with
    # reward 0 instead of starting a new episode, so an episode that ends early is not charged a step of the next
    return FreezeAfterEpisodeEnd(make_lerobot_env(renderer, episode_length=episode_length))


@EnvConfig.register_subclass("ldt_carracing")
@dataclass
class CarRacingEnv(EnvConfig):
    """CarRacing-v3 with continuous actions as ldt's datasets record it: observation.image (96x96 RGB),
    observation.state (the 7 telemetry values of `ldt.env.factory.car_telemetry`), action (steer, gas, brake), 50 fps.

    `--env.renderer=exact|fast|stock` (ldt.env.factory.Renderer): `exact` (default) is ldt's pixel-identical copy of
    gymnasium's drawing, `fast` draws at the frame's resolution (the same physics, other pixels), `stock` is
    gymnasium's own. (The older `--env.fast` flag is gone: `--env.fast=true` chose `exact`, not `fast`.)
    """

    task: str | None = STOCK_ENV_ID
    fps: int = FPS
    episode_length: int = EPISODE_LENGTH
    renderer: str = Renderer.EXACT.value
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
        PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=FRAME_SHAPE),
        STATE: PolicyFeature(type=FeatureType.STATE, shape=(len(TELEMETRY_NAMES),)),
    })
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, PIXELS: OBS_IMAGE, STATE: OBS_STATE,
    })

    def __post_init__(self):
        if self.episode_length <= 0:
            raise ValueError(f"--env.episode_length must be positive, got {self.episode_length}")
        if self.fps != FPS:
            raise ValueError(f"--env.fps is CarRacing's own {FPS} (its physics step), got {self.fps}")
        # an unknown name is refused here (as a ValueError, which draccus reports), not in a worker
        try:
            Renderer(self.renderer)
        except ValueError:
            raise ValueError(f"--env.renderer {self.renderer!r}: choose one of "
                             f"{', '.join(r.value for r in Renderer)}") from None

    @property
    def gym_kwargs(self) -> dict:
        return {"renderer": self.renderer, "episode_length": self.episode_length}

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        make_one = partial(_make_frozen, **self.gym_kwargs)  # picklable: async workers rebuild it by reference
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv([make_one] * n_envs, context="forkserver",
                                            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        else:
            vec = gym.vector.SyncVectorEnv([make_one] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        return {self.type: {0: vec}}


__all__ = ["CarRacingEnv", "TASK"]
