"""The behaviour-policy interface every driver implements: scripted, SB3, and latent (DT/BC)."""

from __future__ import annotations

import numpy as np

from ldt.core.errors import UsageError
from ldt.env.factory import clip_action  # noqa: F401  (every policy clips with the env's own box)


class PolicySpecError(UsageError, ValueError):
    """A policy spec that cannot be parsed or built; the message names the spec (ValueError for older callers).

    Here, below the scheme table (ldt/policies/__init__.py), so that the policy modules the table loads can
    raise it without importing the table back."""


class BehaviourPolicy:
    """A driver that maps the env's raw frame to an action, one episode at a time.

    The collector and the evaluator call, per episode: `reset(env, seed)`, then per step
    `act(obs, env)` -> float32 (3,) action (steer, gas, brake), then `observe(reward)`.
    `obs` is always the env's own (96, 96, 3) uint8 frame; a policy applies its own
    observation transform (ldt.env.factory.ObsTransform) so that datasets stay raw.
    """

    spec: str = ""
    stochastic: bool = True

    def describe(self) -> dict:
        """What `meta/ldt.json` records about this policy: spec, parameters, checkpoint id + hash."""
        return {"spec": self.spec, "type": type(self).__name__}

    def reset(self, env, seed: int) -> None:
        """Start an episode; `seed` is the env's reset seed, so action noise is reproducible."""
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        raise NotImplementedError

    def observe(self, reward: float) -> None:
        """The reward the last action earned (a DT decrements its target return with it)."""


