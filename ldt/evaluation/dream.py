"""Dreams as an evaluator: a latent policy (dt, bc, peers) driven in a world model (ldt.models.world) instead of
CarRacing, with no renderer or encoder (`ldt eval --world-model`, `ldt select-checkpoint --world-model`).

The dream itself (DreamBatch, DreamEnv: the world model stepped on its own data) is ldt.models.world.dreaming's,
the world models' loader ldt.models.world.registry's; both are re-exported here, the dream's user-facing module.
"""

from __future__ import annotations

import functools

import numpy as np

from ldt.core.errors import ContractError, UsageError
from ldt.data.transitions import Transitions
from ldt.models.world.dreaming import PREFIX, DreamBatch, DreamEnv
from ldt.models.world.registry import load_world_model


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


@functools.lru_cache(maxsize=2)
def _dream_data(repo_id: str) -> Transitions:
    """A world model's dataset as transitions, read once per process: `select-checkpoint --world-model` scores
    every snapshot on the same dreams, and reading 303 episodes costs ~3 CPU-s each time."""
    from ldt.data.windows import LatentEpisodes

    return Transitions.from_episodes(LatentEpisodes.load(repo_id))


def dream_evaluate(policy_spec: str, world_model: str, episodes: int = 10, seed: int = 0,
                   max_steps: int = 1000, target_return: float | None = None,
                   stop_uncertainty: float | None = None) -> dict:
    """Mean ± std return of a latent policy over `episodes` dreams from the world model's held-out episodes
    (`stop_uncertainty`: the model's own threshold by default; inf dreams on to termination or `max_steps`); beside
    them the expected returns, each dreamt reward weighted by the model's probability that the episode had not
    terminated before it (`survival`, per dream; which to trust: ldt.models.world.dreaming)."""
    wm, root = load_world_model(world_model)
    policy = dreaming_policy(policy_spec, wm, target_return)
    hold = wm.config.holdout_episodes or []
    if not hold:
        raise ContractError(f"{world_model}: records no held-out episodes to start dreams from")
    from ldt.evaluation.dream_starts import load_starts

    data = load_starts(root) or _dream_data(str(wm.config.dataset["repo_id"]))  # (a checkpoint older than its file)
    rng = np.random.default_rng(seed)
    rows_of = {e: data.rows_of([e]) for e in hold}  # (stored starts hold only the episodes longer than PREFIX)
    long_enough = [e for e, rows in rows_of.items() if len(rows) and data.end[rows[0]] - rows[0] > PREFIX]
    if not long_enough:
        raise ContractError(f"{world_model}: no held-out episode is longer than the {PREFIX}-step real prefix")
    chosen = [int(e) for e in rng.choice(long_enough, size=episodes, replace=True)]
    dreams = DreamBatch(wm, data, chosen, max_steps=max_steps, stop_uncertainty=stop_uncertainty)
    dreams.prime(policy)
    while not dreams.done.all():
        live = np.flatnonzero(~dreams.done)
        res = dreams.step(dreams.act(policy))
        policy.observe_batch(live, res["reward"][live])
    returns = dreams.returns
    return {"policy": str(policy_spec), "world_model": str(world_model), "episodes": len(chosen),
            "dream_episodes": chosen, "returns": [float(x) for x in returns], "lengths": dreams.steps.tolist(),
            "ended_by": list(dreams.ended_by), "mean": float(returns.mean()), "std": float(returns.std()),
            "survival": [float(x) for x in dreams.survival], "expected_returns": [float(x) for x in dreams.expected],
            "expected_mean": float(dreams.expected.mean())}


__all__ = ["PREFIX", "DreamBatch", "DreamEnv", "dream_evaluate", "dreaming_policy", "load_world_model"]
