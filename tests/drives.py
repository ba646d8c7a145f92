"""Recorded drives for the renderer tests: a seeded mix of closed-loop driving, random actions, sweeps,
skids, leaving the playfield and finishing a lap (tests/test_exact_renderer.py, tests/test_lowres_renderer.py)."""

from __future__ import annotations

import math

import numpy as np


def follow_track(u, lookahead: int = 6, speed: float = 45.0) -> np.ndarray:
    """Steer towards a point `lookahead` tiles ahead on the centre line, holding `speed`."""
    x, y = u.car.hull.position
    track = np.asarray([t[2:4] for t in u.track])
    i = int(np.argmin(np.square(track[:, 0] - x) + np.square(track[:, 1] - y)))
    tx, ty = track[(i + lookahead) % len(track)]
    heading = u.car.hull.angle + math.pi / 2
    err = (math.atan2(ty - y, tx - x) - heading + math.pi) % (2 * math.pi) - math.pi
    v = math.hypot(*u.car.hull.linearVelocity)
    return np.array([np.clip(-2.0 * err, -1, 1), 0.5 if v < speed else 0.0, 0.0])


def drive_out(u, speed: float = 40.0) -> np.ndarray:
    """Head radially away from the track's centre until the car leaves the playfield."""
    x, y = u.car.hull.position
    err = (math.atan2(y, x) - (u.car.hull.angle + math.pi / 2) + math.pi) % (2 * math.pi) - math.pi
    v = math.hypot(*u.car.hull.linearVelocity)
    return np.array([np.clip(-2.0 * err, -1, 1), 0.4 if v < speed else 0.0, 0.0])


def segments(seed: int, rng: np.random.Generator):
    """Per seed, a schedule of (kind, length): seeds 0 and 1 mix everything for the full 1000 steps,
    seed 2 drives off the playfield (-100, terminated), seed 3 finishes a lap (terminated)."""
    if seed == 2:
        return [("follow", 80), ("out", 2000)]
    if seed == 3:
        return [("lap", 2000)]
    kinds = ["follow", "random", "follow", "sweep", "follow", "brake", "follow", "grass"]
    return [(kind, int(rng.integers(100, 200) if kind == "follow" else rng.integers(15, 50)))
            for kind in kinds * 5]


def actions(seed: int):
    """One function per step, (unwrapped env) -> action; both envs get the action it returns for
    the reference env (their states are equal, as the tests assert step by step)."""
    for _, act in labelled_actions(seed):
        yield act


def labelled_actions(seed: int):
    """(segment kind, action function) per step: `actions` with what each step is meant to do."""
    rng = np.random.default_rng(1000 + seed)
    for kind, length in segments(seed, rng):
        phase, side = rng.uniform(0, 2 * np.pi), rng.choice([-1.0, 1.0])
        for k in range(length):
            if kind == "follow":
                yield kind, lambda u: follow_track(u)
            elif kind == "lap":
                yield kind, lambda u: follow_track(u, speed=60.0)
            elif kind == "random":
                a = rng.uniform([-1, 0, 0], [1, 1, 1])
                yield kind, lambda u, a=a: a
            elif kind == "sweep":  # full-lock steering sweeps with gas
                yield kind, lambda u, s=math.sin(phase + 0.15 * k): np.array([s, 0.6, 0.0])
            elif kind == "brake":
                yield kind, lambda u, b=0.8 if k % 20 < 10 else 1.0: np.array([0.0, 0.0, b])
            elif kind == "grass":  # veer off the road and skid on the grass
                yield kind, lambda u: np.array([side * 0.7, 1.0, 0.0])
            else:  # out of the playfield
                yield kind, drive_out
