"""`random`: uniform actions from CarRacing's action box, the floor of the skill range."""

from __future__ import annotations

import numpy as np

from ldt.policies.base import BehaviourPolicy


class RandomPolicy(BehaviourPolicy):
    spec = "random"

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        return np.array([self.rng.uniform(-1, 1), self.rng.uniform(0, 1), self.rng.uniform(0, 1)],
                        dtype=np.float32)
