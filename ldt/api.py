"""The Python policy API: `policy = ldt.load_policy(ID_OR_DIR)`, `policy.reset()`, `policy.select_action(obs, reward)`.

It follows lerobot's policy convention (`reset()`, `select_action(...)`) and offers SB3's `predict(obs)`, over the
same `BehaviourPolicy` that `ldt eval` drives, so a 10-line loop in a plain gymnasium `CarRacing-v3` takes the
actions `ldt eval` would take for the same seed. The reward of the previous step is an argument of every call
after the first: a Decision Transformer's return-to-go shrinks by it, and an API where it could be forgotten
would silently leave the conditioning constant.

    import gymnasium as gym
    import ldt

    env = gym.make("CarRacing-v3")
    policy = ldt.load_policy("ID_OR_DIR")            # a dt/bc checkpoint folder or Hub id
    obs, info = env.reset(seed=0)
    policy.reset()
    reward, done, total = None, False, 0.0
    while not done:
        action = policy.select_action(obs, reward)   # reward of the previous step; None on the first
        obs, reward, terminated, truncated, info = env.step(action)
        total, done = total + reward, terminated or truncated
"""

from __future__ import annotations

import numpy as np

from ldt.core.errors import UsageError
from ldt.policies import make_policy


class Policy:
    """A loaded ldt policy for one episode at a time: `reset()`, then `select_action(obs, reward)` per step.

    `obs` is the env's own (96, 96, 3) uint8 frame; the policy applies its own observation transform and
    encoder. Actions are float32 (3,) (steer, gas, brake), inside CarRacing's action box.
    """

    def __init__(self, behaviour):
        self.behaviour = behaviour  # the ldt.policies.BehaviourPolicy doing the work
        self._env = None
        self._started = False
        self.reset()

    @property
    def config(self):
        """The checkpoint's config (model type, context, encoder, target return, ...), where it has one."""
        return getattr(self.behaviour, "config", None)

    def describe(self) -> dict:
        return self.behaviour.describe()

    def reset(self, seed: int | None = None, env=None) -> None:
        """Start an episode. `seed` seeds a stochastic policy's noise (ldt eval passes the env's reset seed);
        `env` is needed only by drivers that read the simulator (the scripted `pursuit` spec)."""
        self._env = env
        self.behaviour.reset(env, 0 if seed is None else int(seed))
        self._started = False

    def select_action(self, obs: np.ndarray, reward: float | None = None) -> np.ndarray:
        """The action for `obs`; `reward` is what the previous action earned (None on an episode's first step)."""
        if self._started:
            if reward is None:
                raise UsageError("select_action(obs, reward): give the reward of the previous step "
                                 "(None only on the first step after reset())")
            self.behaviour.observe(float(reward))
        elif reward is not None:
            raise UsageError("select_action(obs, reward): the first step after reset() has no previous reward; "
                             "pass None (or call reset() at the start of each episode)")
        self._started = True
        return self.behaviour.act(np.asarray(obs, dtype=np.uint8), self._env)

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True,
                reward: float | None = None):
        """SB3's `predict`: (action, state). `episode_start` true resets; after the first step `reward` is
        required as in `select_action` (SB3 has no reward argument; a return-conditioned policy needs it)."""
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset(env=self._env)
        return self.select_action(observation, reward), state


def load_policy(id_or_dir: str, encoder: str | None = None, target_return: float | None = None,
                precision: str = "auto") -> Policy:
    """Load a policy from a checkpoint folder or Hub id (or any `ldt eval --policy` spec, e.g. `pursuit:skill=1`).

    `encoder`: use this encoder folder / Hub id instead of the one the checkpoint records (it must have the
    recorded content hash). `target_return`: a DT's conditioning (default: the checkpoint's). `precision`:
    auto | fp32 | bf16, as `--precision`.
    """

    kwargs: dict = {}
    if encoder is not None:
        kwargs["encoder"] = encoder
    if target_return is not None:
        kwargs["target_return"] = float(target_return)
    if precision != "auto":
        kwargs["precision"] = precision
    behaviour = make_policy(str(id_or_dir), **kwargs)
    if encoder is not None and not hasattr(behaviour, "encoder"):
        raise UsageError(f"load_policy: encoder= applies to latent policy checkpoints; {id_or_dir!r} is not one")
    return Policy(behaviour)


__all__ = ["Policy", "load_policy"]
