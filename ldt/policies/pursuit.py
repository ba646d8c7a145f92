"""`pursuit:skill=S`: a scripted pure-pursuit driver on the track's centre line, of chosen skill.

Skill S in [0, 1] sets the target speed, the lookahead and the action noise together, so one number
spans an expert (S=1, a clean fast lap) down to an erratic driver near `random` (S=0). The mapping
from S to return is measured over 10 seeds per level in the README.
"""

from __future__ import annotations

import math

import numpy as np

from ldt.policies.base import BehaviourPolicy, clip_action
from ldt.core.errors import ConfigError


class PursuitPolicy(BehaviourPolicy):
    stochastic = True

    def __init__(self, skill: float = 1.0):
        if not 0.0 <= skill <= 1.0:
            raise ConfigError(f"pursuit skill must be in [0, 1], got {skill}")
        self.skill = float(skill)
        self.spec = f"pursuit:skill={self.skill:g}"
        s = self.skill
        self.target_speed = 35.0 + 45.0 * s      # world units/s; a lap is ~1000 units in 1000 steps (20 s)
        self.lookahead_base = 2.0                # track points ahead to aim at (each ~6.6 m) ...
        self.lookahead_per_speed = 0.08          # ... plus this many per unit of speed
        self.bend_slowdown = 0.7                # divide the speed by (1 + 0.7 * radians of bend ahead)
        self.bend_window = 6
        self.min_speed = 25.0
        self.steer_gain = 1.6 + 0.8 * s
        self.noise_std = 0.5 * (1.0 - s) ** 2    # Gaussian noise on every action
        # chance per step of starting a stretch of random actions (an inattentive driver)
        self.lapse_rate = 0.04 * (1.0 - s) ** 2
        self.lapse_len = 20

    def describe(self) -> dict:
        return {"spec": self.spec, "type": "pursuit", "params": {"skill": self.skill}}

    def reset(self, env, seed: int) -> None:
        super().reset(env, seed)
        self._nearest = 0
        self._lapse_left = 0
        self._lapse_action = np.zeros(3)

    def _nearest_track_index(self, track: np.ndarray, pos: np.ndarray) -> int:
        # search a window around the last index: the car moves a few points a step at most
        n = len(track)
        idx = (self._nearest + np.arange(-10, 30)) % n
        d = np.sum((track[idx] - pos) ** 2, axis=1)
        self._nearest = int(idx[int(np.argmin(d))])
        return self._nearest

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        core = env.unwrapped
        if getattr(self, "_track_xy", None) is None or self._track_id != id(core.track):
            self._track_xy = np.array([[t[2], t[3]] for t in core.track], dtype=np.float64)
            self._track_id = id(core.track)
            self._nearest = 0
        hull = core.car.hull
        pos = np.array(hull.position, dtype=np.float64)
        i = self._nearest_track_index(self._track_xy, pos)
        speed = float(np.linalg.norm(hull.linearVelocity))
        # aim further ahead the faster we go: a fixed point would cut hairpins at low speed
        look = int(round(self.lookahead_base + self.lookahead_per_speed * speed))
        target = self._track_xy[(i + look) % len(self._track_xy)]
        local = hull.GetLocalPoint((float(target[0]), float(target[1])))  # (x right, y forward)
        heading_err = math.atan2(local[0], local[1])
        steer = self.steer_gain * heading_err

        # slow down for corners: the curvature over the next stretch of track
        # look as far ahead as it takes to brake: further at speed
        window = int(self.bend_window + speed / 4)
        ahead = self._track_xy[(i + np.arange(0, window)) % len(self._track_xy)]
        seg = np.diff(ahead, axis=0)
        ang = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        bend = float(np.max(np.abs(ang - ang[0])))
        v_target = max(self.min_speed, self.target_speed / (1.0 + self.bend_slowdown * bend))
        # no throttle while the wheels are turned hard: the rear-drive car spins out
        gas = np.clip(0.1 * (v_target - speed), 0.0, 1.0) * max(0.0, 1.0 - abs(np.clip(steer, -1, 1)))
        brake = np.clip(0.05 * (speed - v_target - 5.0), 0.0, 0.8)
        action = np.array([steer, gas, brake])

        if self._lapse_left > 0:
            self._lapse_left -= 1
            action = self._lapse_action
        elif self.rng.random() < self.lapse_rate:
            self._lapse_left = self.lapse_len
            self._lapse_action = np.array([self.rng.uniform(-1, 1), self.rng.uniform(0, 1), self.rng.uniform(0, 0.3)])
            action = self._lapse_action
        if self.noise_std > 0:
            action = action + self.rng.normal(0.0, self.noise_std, size=3)
        return clip_action(action)
