"""The one place that makes CarRacing and defines the model's observation transform."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import gymnasium as gym
import numpy as np

from ldt.core.argtypes import nonneg_int, positive_int
from ldt.core.errors import UsageError

STOCK_ENV_ID = "CarRacing-v3"
FAST_ENV_ID = "ldt/CarRacing-v3"  # registered on `import ldt`; pixel-identical to STOCK_ENV_ID
LOWRES_ENV_ID = "ldt/CarRacingLowRes-v3"  # registered on `import ldt`; same physics, frames drawn at 4x96
# Which code draws the frames (physics, rewards and tracks are gymnasium's in all three):
# gymnasium's own, ldt's pixel-identical faster copy (the default), or ldt's drawing at the model's scale.
RENDERERS = {"stock": STOCK_ENV_ID, "exact": FAST_ENV_ID, "fast": LOWRES_ENV_ID}
DEFAULT_RENDERER = "exact"
FPS = 50  # CarRacing's own metadata["render_fps"]
ACTION_NAMES = ["steer", "gas", "brake"]
FRAME_SHAPE = (96, 96, 3)
# observation.state: what CarRacing's indicator bar draws (`CarRacing._render_indicators`), unscaled
TELEMETRY_NAMES = ["speed", "wheel_omega_0", "wheel_omega_1", "wheel_omega_2", "wheel_omega_3",
                   "steering_angle", "angular_velocity"]


def resolve_renderer(fast: bool | str = True, renderer: str | None = None) -> str:
    """The renderer's name (a key of RENDERERS).

    `fast` is the older flag every stage passes along (True: exact, False: stock) or a renderer's name,
    so one value travels from the command line to each worker's env; `renderer`, if given, wins."""
    if renderer is None and not isinstance(fast, str):
        return DEFAULT_RENDERER if fast else "stock"
    name = renderer if renderer is not None else fast
    if name not in RENDERERS:
        raise ValueError(f"unknown renderer {name!r}: choose one of {', '.join(RENDERERS)}")
    return name


def add_renderer_argument(parser) -> None:
    """`--renderer` (and the older `--stock-env`, the same as `--renderer stock`) on a verb's parser."""
    parser.add_argument("--renderer", choices=list(RENDERERS), default=None,
                        help="what draws the frames: exact (default; pixel-identical to gymnasium's CarRacing-v3, "
                             "faster), fast (the same physics, drawn at the frame's resolution: other pixels, "
                             "~8x stock), stock (gymnasium's own)")
    parser.add_argument("--stock-env", action="store_true", help="the same as --renderer stock")


def add_validation_arguments(parser, per: str) -> None:
    """The flags of a choice made on validation episodes (`ldt select-target`, `ldt select-checkpoint`): how many
    per `per` (a candidate, a snapshot), their seeds' base, their length, processes and renderer."""
    parser.add_argument("--episodes", type=positive_int, default=5, help=f"validation episodes per {per}")
    parser.add_argument("--seed", type=nonneg_int, default=DEFAULT_VAL_SEED,
                        help=f"draws the validation env seeds (default {DEFAULT_VAL_SEED}, not eval's default)")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="cut validation episodes at T steps")
    parser.add_argument("--workers", type=positive_int, default=1, help="evaluation processes")
    add_renderer_argument(parser)  # recorded beside the choice


def renderer_from_args(args) -> str:
    """The renderer a verb's `--renderer` / `--stock-env` name; both at once must agree."""
    renderer = getattr(args, "renderer", None)
    if getattr(args, "stock_env", False):
        if renderer not in (None, "stock"):
            raise UsageError(f"--stock-env contradicts --renderer {renderer}: give one of them")
        return "stock"
    return resolve_renderer(True, renderer)


def meta_renderer(meta: dict) -> str:
    """The renderer that made a dataset, from its meta/ldt.json (older datasets: their `fast_env` flag)."""
    if "renderer" in meta:
        return resolve_renderer(True, meta["renderer"])
    return resolve_renderer(bool(meta.get("fast_env", True)))


SEED_HIGH = 2**31 - 1
DEFAULT_VAL_SEED = 2_000_003  # draws validation seeds: not eval's default base, nor any collect default


def draw_seeds(seed: int, n: int) -> list[int]:
    """n distinct env seeds drawn from `seed`; a longer list extends a shorter one (resume).

    Every verb that plays episodes (collect, eval, select-target, reproduce, benchmark) draws its reset
    seeds here, so the same `--seed` means the same tracks everywhere."""
    rng = np.random.default_rng(seed)
    out: list[int] = []
    seen: set[int] = set()
    while len(out) < n:
        s = int(rng.integers(0, SEED_HIGH))
        if s not in seen:
            seen.add(s)
            out.append(s)
    return out


def make_env(fast: bool | str = True, render_mode: str | None = None, max_episode_steps: int | None = None,
             renderer: str | None = None, **kwargs) -> gym.Env:
    """CarRacing with continuous actions, drawn by a renderer (see `resolve_renderer`; default exact)."""
    return gym.make(RENDERERS[resolve_renderer(fast, renderer)], render_mode=render_mode,
                    max_episode_steps=max_episode_steps, continuous=True, **kwargs)


def car_telemetry(env: gym.Env) -> np.ndarray:
    """float32 (7,) in TELEMETRY_NAMES order, read from the car's Box2D bodies as `_render_indicators` does.

    Speed is the hull's linear speed, the wheel values are the ABS sensors' angular speeds (front
    wheels 0-1, rear 2-3), the steering angle is wheel 0's joint angle and the last value the hull's
    angular velocity; the indicator bar draws these same quantities scaled (0.02, 0.01, -10, -0.8).
    """
    car = env.unwrapped.car
    if car is None:
        raise RuntimeError("car_telemetry needs an env that has been reset")
    vx, vy = car.hull.linearVelocity
    return np.array([np.sqrt(np.square(vx) + np.square(vy)),
                     *(w.omega for w in car.wheels),
                     car.wheels[0].joint.angle,
                     car.hull.angularVelocity], dtype=np.float32)


def env_id(fast: bool | str, renderer: str | None = None) -> str:
    return RENDERERS[resolve_renderer(fast, renderer)]


# CarRacing's indicator bar (speed, ABS, steering, gyro) is the bottom eighth of every frame: rows
# [84, 96) of 96, drawn in the bottom 5/40 of the 800-row window; the transform's resize keeps the fraction
BAR_ROWS = 1 / 8


def bar_rows(height: int) -> int:
    """How many bottom rows of a `height`-row frame hold the indicator bar (at least one)."""
    return max(1, round(height * BAR_ROWS))


@dataclass(frozen=True)
class ObsTransform:
    """Frame (96, 96, 3) uint8 RGB -> model input (size, size) uint8; the paper's 64x64 grayscale.

    Every stage (PPO, VAE training, encoding, online evaluation) calls this one definition, and
    checkpoints record it with `to_dict` so a consumer can refuse a mismatch.
    """

    size: int = 64
    grayscale: bool = True

    @property
    def channels(self) -> int:
        return 1 if self.grayscale else 3

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, C) of the transformed frame."""
        return (self.size, self.size, self.channels)

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        """(96, 96, 3) or (N, 96, 96, 3) uint8 -> (size, size, C) or (N, size, size, C) uint8."""
        if frame.ndim == 4:
            return np.stack([self(f) for f in frame])
        if frame.shape[-1] != 3 or frame.ndim != 3:
            raise ValueError(f"ObsTransform expects (H, W, 3) RGB frames, got shape {frame.shape}")
        out = frame
        if out.shape[0] != self.size or out.shape[1] != self.size:
            # INTER_AREA: the standard anti-aliased downscale
            out = cv2.resize(out, (self.size, self.size), interpolation=cv2.INTER_AREA)
        if self.grayscale:
            out = cv2.cvtColor(out, cv2.COLOR_RGB2GRAY)[..., None]
        return np.ascontiguousarray(out, dtype=np.uint8)

    def to_dict(self) -> dict:
        return {"name": "resize_gray" if self.grayscale else "resize", **asdict(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "ObsTransform":
        return cls(size=int(d["size"]), grayscale=bool(d["grayscale"]))


class TransformObservation(gym.ObservationWrapper):
    """Applies an ObsTransform inside the env, for SB3 policies (CnnPolicy wants (H, W, C) uint8)."""

    def __init__(self, env: gym.Env, transform: ObsTransform = ObsTransform()):
        super().__init__(env)
        self.transform = transform
        self.observation_space = gym.spaces.Box(0, 255, transform.shape, dtype=np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.transform(observation)


ACTION_LOW = np.array([-1.0, 0.0, 0.0])
ACTION_HIGH = np.array([1.0, 1.0, 1.0])


def clip_action(action: np.ndarray) -> np.ndarray:
    """Into CarRacing's box (steer [-1, 1], gas and brake [0, 1]), as float32: what the env is given.

    One action (any shape holding 3 values) -> (3,); a batch (B, 3) -> (B, 3), clipped in one call.
    """
    a = np.asarray(action, dtype=np.float64)
    a = a.reshape(3) if a.size == 3 else a.reshape(-1, 3)
    return np.clip(a, ACTION_LOW, ACTION_HIGH).astype(np.float32)
