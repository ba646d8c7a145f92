"""Dreams: episodes played in a world model (ldt.models.world) instead of CarRacing, with no renderer or encoder.

A dream starts from the first `prefix` real steps of a held-out episode of the world model's dataset (its return
so far counts), then the policy acts on latents and the world model answers with the next latent, the reward and
whether the episode terminated. It ends on predicted termination (probability > 0.5), where the ensemble's members
disagree beyond the model's `stop_uncertainty` (set on holdout), or at `max_steps` steps in all.

`DreamBatch` steps B dreams at once (one model call per step); `DreamEnv` is one dream as a gymnasium env.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ldt.core.errors import ContractError, UsageError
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
        self.now = firsts + prefix                                                      # (B,) the first dreamt row
        z, a, r, m = data.history(self.now, self.h)
        self.z, self.a, self.r, self.m = z, a, r, m                                       # (B, H, ...)
        self.a[:, -1] = 0.0  # the action at "now" is the policy's to choose
        self.returns = np.array([float(data.r[s:s + p].sum()) for s, p in zip(firsts, prefix)])  # the real prefix's
        self.steps = prefix.copy()
        self.done = np.zeros(len(firsts), bool)
        self.ended_by = np.array([""] * len(firsts), dtype=object)

    def latents(self) -> np.ndarray:
        return self.z[:, -1].numpy().copy()                                               # (B, D)

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Advance the live dreams by `actions` (B, 3); ended ones stay as they are. Rewards of this step."""
        live = ~self.done
        self.a[:, -1] = torch.as_tensor(np.asarray(actions, np.float32))
        out = self.model.step(self.z, self.a, self.r, self.m)
        reward = np.where(live, out["reward"].numpy(), 0.0)
        self.returns += reward
        self.steps += live
        term = out["term"].numpy() > 0.5
        unsure = (out["uncertainty"].numpy() > self.stop) if self.stop is not None else np.zeros_like(term)
        limit = self.steps >= self.max_steps
        for name, hit in (("termination", term), ("uncertainty", unsure), ("max_steps", limit)):
            self.ended_by[live & hit & (self.ended_by == "")] = name
        keep = torch.from_numpy(live)[:, None, None]
        z_next = torch.cat([self.z[:, 1:], out["z"].unsqueeze(1)], dim=1)
        self.z = torch.where(keep, z_next, self.z)
        self.a = torch.where(keep, torch.cat([self.a[:, 1:], torch.zeros_like(self.a[:, :1])], dim=1), self.a)
        self.r = torch.where(keep[..., 0], torch.cat([self.r[:, 1:], out["reward"].unsqueeze(1)], dim=1), self.r)
        self.m = torch.where(keep[..., 0], torch.cat([self.m[:, 1:], torch.ones_like(self.m[:, :1])], dim=1), self.m)
        self.done |= live & (term | unsure | limit)
        return {"reward": reward, "terminated": live & term, "truncated": live & ~term & (unsure | limit),
                "uncertainty": out["uncertainty"].numpy()}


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


def load_world_model(id_or_dir: str):
    """(world model in eval mode, its checkpoint folder) from a folder or Hub id; its class is the registered one
    of its config's model_type (ldt.models.registry's world models)."""
    from ldt.hub import resolve_checkpoint
    from ldt.models.registry import world_model_entry, world_model_types

    resolved = resolve_checkpoint(id_or_dir)
    config = Path(resolved.root) / "config.json"
    model_type = json.loads(config.read_text()).get("model_type") if config.is_file() else None
    if model_type not in world_model_types():
        raise ContractError(f"{id_or_dir}: not a world model (config.json model_type {model_type!r}, not one of "
                            f"{', '.join(world_model_types())}); train one with `ldt train-world-model`")
    model_cls = world_model_entry(model_type)[0]
    with contextlib.redirect_stdout(io.StringIO()):  # PyTorchModelHubMixin: "Loading weights from local directory"
        model = model_cls.from_pretrained(str(resolved.root)).eval()
    return model, Path(resolved.root)


def dreaming_policy(policy_spec: str, wm, target_return: float | None = None):
    """A latent policy (dt, bc, peers) ready to act on the world model's latents; refused if it reads another
    encoder's latents or needs the car's telemetry, which a dream has not."""
    from ldt.policies.latent_policy import LatentPolicy, load_latent_model

    model, _ = load_latent_model(policy_spec)
    want, got = (model.config.encoder or {}).get("hash"), (wm.config.encoder or {}).get("hash")
    if want != got:
        raise ContractError(f"the policy reads latents of encoder {str(want)[:12]}…, the world model dreams in "
                            f"those of {str(got)[:12]}…; refusing to mix them")
    if getattr(model.config, "use_state", False):
        raise UsageError(f"{policy_spec}: trained with --use-state; a dream has no car telemetry")
    return LatentPolicy(model, None, spec=str(policy_spec), checkpoint_hash="", target_return=target_return)


def dream_evaluate(policy_spec: str, world_model: str, episodes: int = 10, seed: int = 0,
                   max_steps: int = 1000, target_return: float | None = None) -> dict:
    """Mean ± std return of a latent policy over `episodes` dreams from the world model's held-out episodes."""
    from ldt.data.windows import LatentEpisodes

    wm, root = load_world_model(world_model)
    policy = dreaming_policy(policy_spec, wm, target_return)
    hold = wm.config.holdout_episodes or []
    if not hold:
        raise ContractError(f"{world_model}: records no held-out episodes to start dreams from")
    data = Transitions.from_episodes(LatentEpisodes.load(wm.config.dataset["repo_id"]))
    rng = np.random.default_rng(seed)
    long_enough = [e for e in hold if data.end[data.rows_of([e])[0]] - data.rows_of([e])[0] > PREFIX]
    if not long_enough:
        raise ContractError(f"{world_model}: no held-out episode is longer than the {PREFIX}-step real prefix")
    chosen = [int(e) for e in rng.choice(long_enough, size=episodes, replace=True)]
    dreams = DreamBatch(wm, data, chosen, max_steps=max_steps)
    policy.start_batch(len(chosen))
    policy.returns_to_go -= dreams.returns  # the prefix's return is earned already
    slots = np.arange(len(chosen))
    while not dreams.done.all():
        actions = policy.act_batch(slots, None, latents=dreams.latents())
        res = dreams.step(actions)
        policy.observe_batch(slots, res["reward"])
    returns = dreams.returns
    return {"policy": str(policy_spec), "world_model": str(world_model), "episodes": len(chosen),
            "dream_episodes": chosen, "returns": [float(x) for x in returns], "lengths": dreams.steps.tolist(),
            "ended_by": list(dreams.ended_by), "mean": float(returns.mean()), "std": float(returns.std())}


__all__ = ["PREFIX", "DreamBatch", "DreamEnv", "dream_evaluate", "dreaming_policy", "load_world_model"]
