"""The behaviour-policy interface every driver implements: scripted, SB3, and latent (DT/BC)."""

from __future__ import annotations

import numpy as np

from ldt.errors import UsageError


class PolicySpecError(UsageError, ValueError):
    """A policy spec that cannot be parsed or built; the message names the spec (ValueError for older callers).

    Here, below the scheme table (ldt/policies/__init__.py), so that the policy modules the table loads can
    raise it without importing the table back."""


class BehaviourPolicy:
    """A driver that maps the env's raw frame to an action, one episode at a time.

    The collector and the evaluator call, per episode: `reset(env, seed)`, then per step
    `act(obs, env)` -> float32 (3,) action (steer, gas, brake), then `observe(reward)`.
    `obs` is always the env's own (96, 96, 3) uint8 frame; a policy applies its own
    observation transform (ldt.env.ObsTransform) so that datasets stay raw.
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


_ACTION_LOW = np.array([-1.0, 0.0, 0.0])
_ACTION_HIGH = np.array([1.0, 1.0, 1.0])


def clip_action(action: np.ndarray) -> np.ndarray:
    """Into CarRacing's box (steer [-1, 1], gas and brake [0, 1]), as float32: what the env is given.

    One action (any shape holding 3 values) -> (3,); a batch (B, 3) -> (B, 3), clipped in one call.
    """
    a = np.asarray(action, dtype=np.float64)
    a = a.reshape(3) if a.size == 3 else a.reshape(-1, 3)
    return np.clip(a, _ACTION_LOW, _ACTION_HIGH).astype(np.float32)
