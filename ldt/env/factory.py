"""The one place that makes CarRacing and defines the model's observation transform."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import StrEnum

import cv2
import gymnasium as gym
import numpy as np

from ldt.core.argtypes import nonneg_int, positive_int
from ldt.core.errors import ContractError, UsageError

STOCK_ENV_ID = "CarRacing-v3"
EXACT_ENV_ID = "ldt/CarRacing-v3"  # registered on `import ldt`; pixel-identical to STOCK_ENV_ID
LOWRES_ENV_ID = "ldt/CarRacingLowRes-v3"  # registered on `import ldt`; same physics, frames drawn at 4x96


class Renderer(StrEnum):
    """Which code draws the frames; physics, rewards and tracks are gymnasium's in all three.

    One value goes from `--renderer` to every worker's env and into meta/ldt.json and config.json (a `str`, so it
    pickles and serialises as its name)."""

    EXACT = "exact"  # ldt's pixel-identical, faster copy of gymnasium's drawing (ldt/env/exact_renderer.py)
    FAST = "fast"  # ldt's drawing at the frame's own resolution: other pixels, ~8x stock (ldt/env/lowres_renderer.py)
    STOCK = "stock"  # gymnasium's own CarRacing-v3

    @property
    def env_id(self) -> str:
        return {Renderer.EXACT: EXACT_ENV_ID, Renderer.FAST: LOWRES_ENV_ID, Renderer.STOCK: STOCK_ENV_ID}[self]

    @classmethod
    def parse(cls, value: "Renderer | str", where: str = "renderer") -> "Renderer":
        """A renderer from its name; anything else is refused naming where it came from."""
        try:
            return cls(value)
        except ValueError:
            raise ContractError(f"{where}: unknown renderer {value!r}; choose one of "
                                f"{', '.join(r.value for r in cls)}") from None


DEFAULT_RENDERER = Renderer.EXACT

# ldt's renderers as gymnasium envs, registered on import of this module (make_env's home), with the stock spec
for _id, _entry in ((EXACT_ENV_ID, "ldt.env.exact_renderer:ExactCarRacing"),
                    (LOWRES_ENV_ID, "ldt.env.lowres_renderer:LowResCarRacing")):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry, max_episode_steps=1000, reward_threshold=900)
FPS = 50  # CarRacing's own metadata["render_fps"]
ACTION_NAMES = ["steer", "gas", "brake"]
FRAME_SHAPE = (96, 96, 3)
# observation.state: what CarRacing's indicator bar draws (`CarRacing._render_indicators`), unscaled
TELEMETRY_NAMES = ["speed", "wheel_omega_0", "wheel_omega_1", "wheel_omega_2", "wheel_omega_3",
                   "steering_angle", "angular_velocity"]


def add_renderer_argument(parser) -> None:
    """`--renderer` (and the older `--stock-env`, the same as `--renderer stock`) on a verb's parser."""
    parser.add_argument("--renderer", choices=[r.value for r in Renderer], default=None,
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
    from ldt.core.devices import add_device_argument

    add_device_argument(parser)


def renderer_from_args(args) -> Renderer:
    """The renderer a verb's `--renderer` / `--stock-env` name; both at once must agree."""
    renderer = getattr(args, "renderer", None)
    if getattr(args, "stock_env", False):
        if renderer not in (None, "stock"):
            raise UsageError(f"--stock-env contradicts --renderer {renderer}: give one of them")
        return Renderer.STOCK
    return DEFAULT_RENDERER if renderer is None else Renderer.parse(renderer, "--renderer")


def renderer_of_meta(meta: dict, where: str = "meta/ldt.json") -> Renderer:
    """The renderer that made a dataset or checkpoint, from its metadata. The one reader of the older
    `fast_env` flag (true: exact, false: stock), which nothing writes any more."""
    if "renderer" in meta:
        return Renderer.parse(meta["renderer"], f"{where} field 'renderer'")
    return DEFAULT_RENDERER if meta.get("fast_env", True) else Renderer.STOCK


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


def make_env(renderer: Renderer | str = DEFAULT_RENDERER, render_mode: str | None = None,
             max_episode_steps: int | None = None, **kwargs) -> gym.Env:
    """CarRacing with continuous actions, its frames drawn by `renderer`."""
    return gym.make(Renderer.parse(renderer).env_id, render_mode=render_mode, max_episode_steps=max_episode_steps,
                    continuous=True, **kwargs)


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
