"""Dreams: episodes played in a world model (ldt.models.world) instead of CarRacing, with no renderer or encoder.

A dream starts from the first `prefix` real steps of a held-out episode of the world model's dataset (its return
so far counts), then the policy acts on latents and the world model answers with the next latent, the reward and
whether the episode terminated. It ends on predicted termination (probability > 0.5), where the ensemble's members
disagree beyond the model's `stop_uncertainty` (set on holdout), or at `max_steps` steps in all.

A dream's `returns` sum its rewards up to where it ends (the p > 0.5 call included). `expected` is the return
under the model's termination probability p instead: each dreamt reward counts with the probability that no
termination came before it (`survival`, the product of 1 - p; Dreamer's continuation weights without the
discount; a dream that ends on the call has survival 0). Which is right depends on how well the model's p is
calibrated for a rare event: in the tests' linear world (real episodes terminate 74% of the time) the call alone
ends 15-25% of dreams and the survival expects about as many terminations as really happened; at 303 CarRacing
episodes (1 terminates) the call never fires and a world model's p still leaves a survival of ~0.9 after ~250
dreamt steps, where the same policies' real episodes almost never terminate. So both are kept and reported.

`DreamBatch` steps B dreams at once (one model call per step); `DreamEnv` is one dream as a gymnasium env;
`branch_points` draws where dreams branch off real episodes (`ldt imagine`, `ldt train mopo`). They take a loaded
world model and its data, and import no registry: a trainer that dreams (ldt.training.mopo) uses them as they are.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from ldt.core.errors import ContractError
from ldt.data.transitions import Transitions

PREFIX = 20  # real steps before a dream takes over


class DreamBatch:
    """B dreams stepped at once; `prefix` (one for all, or one per dream) real steps of each episode come first
    (`ldt imagine` starts its dreams part-way into real episodes); `stop_uncertainty` inf never stops on it."""

    def __init__(self, model, data: Transitions, episodes: list[int], prefix: int | np.ndarray = PREFIX,
                 max_steps: int = 1000, stop_uncertainty: float | None = None):
        self.model, self.data, self.h = model, data, int(model.config.history)
        self.stop = model.config.stop_uncertainty if stop_uncertainty is None else stop_uncertainty
        firsts = np.array([int(data.rows_of([e])[0]) for e in episodes], dtype=np.int64)
        self.max_steps = np.broadcast_to(np.asarray(max_steps, dtype=np.int64), firsts.shape)  # prefix included
        prefix = np.broadcast_to(np.asarray(prefix, dtype=np.int64), firsts.shape)
        short = [e for e, s, p in zip(episodes, firsts, prefix) if data.end[s] - s <= p]
        if short:
            raise ContractError(f"episodes {short} are not longer than the dream's real prefix ({prefix.max()} steps)")
        self.firsts, self.now = firsts, firsts + prefix                                  # (B,) the first dreamt row
        z, a, r, m = data.history(self.now, self.h)
        self.z, self.a, self.r, self.m = z, a, r, m                                       # (B, H, ...)
        self.a[:, -1] = 0.0  # the action at "now" is the policy's to choose
        self.returns = np.array([float(data.r[s:s + p].sum()) for s, p in zip(firsts, prefix)])  # the real prefix's
        self.survival = np.ones(len(firsts))  # P(no termination yet) under the model; the real prefix's is 1
        self.expected = self.returns.copy()    # the return weighted by it
        self.steps = prefix.copy()
        self.done = np.zeros(len(firsts), bool)
        self.ended_by = np.array([""] * len(firsts), dtype=object)

    def latents(self) -> np.ndarray:
        return self.z[:, -1].numpy().copy()                                               # (B, D)

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Advance the live dreams by `actions` (B, 3; rows of ended dreams are ignored); ended ones stay as they
        are and cost nothing (the model runs on the live rows only). Rewards of this step (0 for ended dreams)."""
        live = np.flatnonzero(~self.done)
        n = len(self.done)
        reward, term, unsure = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        uncertainty, p_term = np.zeros(n), np.zeros(n)
        if len(live) == 0:
            return {"reward": reward, "terminated": term, "truncated": term.copy(), "uncertainty": uncertainty,
                    "p_terminated": p_term}
        rows = torch.from_numpy(live)
        a = self.a[rows].clone()
        a[:, -1] = torch.as_tensor(np.asarray(actions, np.float32)[live])
        out = self.model.step(self.z[rows], a, self.r[rows], self.m[rows])
        reward[live], uncertainty[live] = out["reward"].numpy(), out["uncertainty"].numpy()
        p_term[live] = out["term"].numpy()
        term[live] = p_term[live] > 0.5
        if self.stop is not None:
            unsure[live] = out["uncertainty"].numpy() > self.stop
        self.returns += reward  # (0 for ended dreams)
        self.expected += self.survival * reward
        self.survival[live] *= 1.0 - p_term[live]
        self.survival[term] = 0.0
        self.steps[live] += 1
        limit = np.zeros(n, bool)
        limit[live] = self.steps[live] >= self.max_steps[live]
        for name, hit in (("termination", term), ("uncertainty", unsure), ("max_steps", limit)):
            self.ended_by[hit & (self.ended_by == "")] = name
        # slide each live window one step: the new latent, the action just taken, the reward it earned
        self.z[rows] = torch.cat([self.z[rows, 1:], out["z"].unsqueeze(1)], dim=1)
        self.a[rows] = torch.cat([a[:, 1:], torch.zeros_like(a[:, :1])], dim=1)
        self.r[rows] = torch.cat([self.r[rows, 1:], out["reward"].unsqueeze(1)], dim=1)
        self.m[rows] = torch.cat([self.m[rows, 1:], torch.ones_like(self.m[rows, :1])], dim=1)
        ended = term | unsure | limit
        self.done |= ended
        return {"reward": reward, "terminated": term, "truncated": ~term & ended, "uncertainty": uncertainty,
                "p_terminated": p_term}  # (the members' mean probability: a learner's soft terminal)

    def prime(self, policy) -> None:
        """Give a latent policy (ldt.policies.latent_policy) each dream's real prefix as its context: the last
        `policy.context` real steps with their timesteps and what was earned before each, so its first dreamt
        action sees what it would have seen at that step of the real episode (not an empty episode start)."""
        k = int(policy.context)
        idx = self.now[:, None] - k + np.arange(k)                                     # (B, K), newest last
        mask = idx >= self.firsts[:, None]
        idx = np.where(mask, idx, self.now[:, None] - 1)
        # earned before row j of each episode: a cumulative sum over the prefixes only, not the whole dataset
        r = self.data.r.numpy()
        earned = np.stack([np.concatenate([[0.0], np.cumsum(r[f:n], dtype=np.float64)])[i - f]
                           for f, n, i in zip(self.firsts, self.now, idx)]) * mask
        z, a = self.data.z[idx].numpy() * mask[..., None], self.data.a[idx].numpy() * mask[..., None]
        policy.start_batch(len(self.now))
        policy.prime_batch(np.arange(len(self.now)), z, a, earned, idx - self.firsts[:, None], mask,
                           now=self.now - self.firsts, earned_now=self.returns)

    def act(self, policy) -> np.ndarray:
        """The policy's actions (B, 3) for the live dreams (zeros for ended ones, which step ignores)."""
        live = np.flatnonzero(~self.done)
        actions = np.zeros((len(self.done), 3), np.float32)
        if len(live):
            actions[live] = policy.act_batch(live, None, latents=self.z[torch.from_numpy(live), -1].numpy())
        return actions


class DreamEnv(gym.Env):
    """One dream as a gymnasium env: observation the latent (D,), CarRacing's action box."""

    metadata = {"render_modes": []}

    def __init__(self, model, data: Transitions, episodes: list[int], prefix: int = PREFIX, max_steps: int = 1000):
        self.model, self.data, self.episodes = model, data, list(episodes)
        self.prefix, self.max_steps = prefix, max_steps
        d = int(model.config.latent_dim)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (d,), np.float32)
        self.action_space = gym.spaces.Box(np.array([-1, 0, 0], np.float32), np.array([1, 1, 1], np.float32))
        self.batch = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        episode = self.episodes[int(self.np_random.integers(len(self.episodes)))]
        self.batch = DreamBatch(self.model, self.data, [episode], self.prefix, self.max_steps)
        return self.batch.latents()[0].astype(np.float32), {"episode": episode, "prefix_return": self.batch.returns[0]}

    def step(self, action):
        res = self.batch.step(np.asarray(action, np.float32)[None])
        obs = self.batch.latents()[0].astype(np.float32)
        return (obs, float(res["reward"][0]), bool(res["terminated"][0]), bool(res["truncated"][0]),
                {"uncertainty": float(res["uncertainty"][0])})


def branch_points(data, episodes: list[int], n: int, history: int, rng) -> tuple[list[int], np.ndarray]:
    """n (episode, offset) draws (`rng` a numpy Generator): offsets leave the history before and at least two real
    steps after. Where `ldt imagine` and `ldt train mopo` branch dreams off real episodes."""
    lengths = {e: int(data.end[data.rows_of([e])[0]] - data.rows_of([e])[0]) for e in episodes}
    usable = [e for e in episodes if lengths[e] > history + 2]
    if not usable:
        raise ContractError(f"no episode is longer than the world model's {history}-step history + 2")
    eps = [int(e) for e in rng.choice(usable, size=n, replace=True)]
    return eps, np.array([int(rng.integers(history, lengths[e] - 1)) for e in eps], np.int64)



__all__ = ["PREFIX", "DreamBatch", "DreamEnv", "branch_points"]
