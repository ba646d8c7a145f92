"""Imagination as data (`ldt imagine`): policies driven in a world model's dream from points part-way into real
episodes, the continuations that promise more than what really happened kept as a dataset (ldt.data.imagined).

Each dream starts at a random step t of a real episode the world model trained on (after its history's worth of
steps), with the real history before it; the policy then acts on latents for up to `horizon` steps. It stops on
predicted termination, where the ensemble's members disagree beyond the model's threshold (unless
`uncertainty_stop=False`), or at the horizon. The filter (MBRCSL-style stitching, with MOPO's pessimism) keeps a
continuation when its predicted return minus `pessimism` × (its summed uncertainty × the data's reward spread)
beats the real return over the steps both ran from t (a dream that outlives the real episode gains nothing by it): only what the dream says is better, discounted by how unsure
it is, becomes data. `filter=False` keeps every continuation (the ablation).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ldt.core.errors import UsageError
from ldt.data.imagined import Segment, write_imagined_dataset
from ldt.env.factory import clip_action
from ldt.evaluation.dream import dreaming_policy
from ldt.models.world.dreaming import DreamBatch, branch_points
from ldt.models.world.registry import load_world_model


def _dream(wm, data, policy, eps, offsets, horizon, noise, uncertainty_stop, rng) -> tuple[list, np.ndarray]:
    """Roll `policy` out from every start; per dream its (latent, action, reward, uncertainty) steps and how it ended."""
    dreams = DreamBatch(wm, data, eps, prefix=offsets, max_steps=offsets + horizon,
                        stop_uncertainty=None if uncertainty_stop else float("inf"))
    dreams.prime(policy)  # the real history before each start is the policy's context, with its true timesteps
    from ldt.core.progress import progress_bar

    steps = [[] for _ in eps]
    terminated = np.zeros(len(eps), bool)
    bar = progress_bar(total=int(horizon), desc=f"imagine {policy.spec}", unit="step", dynamic_ncols=True)
    while not dreams.done.all():
        bar.update(1)
        bar.set_postfix_str(f"{int((~dreams.done).sum())} of {len(eps)} dreams on")
        live, latents = np.flatnonzero(~dreams.done), dreams.latents()
        actions = dreams.act(policy)
        if noise:
            actions[live] = clip_action(actions[live] + rng.normal(0.0, noise, (len(live), 3))).reshape(-1, 3)
            policy.actions[live, -1] = actions[live]  # its context holds the action taken, not the one proposed
        res = dreams.step(actions)
        policy.observe_batch(live, res["reward"][live])
        for b in live:
            steps[b].append((latents[b], actions[b], float(res["reward"][b]), float(res["uncertainty"][b])))
        terminated |= res["terminated"]
    bar.close()
    return steps, terminated


def _segment(data, episode: int, offset: int, steps: list, terminated: bool, policy_index: int, seed: int) -> Segment:
    first = int(data.rows_of([episode])[0])
    rows = np.arange(first, first + offset)
    z, a, r, u = (np.array(x) for x in zip(*steps))
    return Segment(latents=np.concatenate([data.z[rows].numpy(), z]), actions=np.concatenate([data.a[rows].numpy(), a]),
                   rewards=np.concatenate([data.r[rows].numpy(), r]), uncertainty=np.concatenate([np.zeros(offset), u]),
                   real=offset, terminated=bool(terminated), seed=seed, policy_index=policy_index)


def _start_episodes(episodes, holdout: list[int], top_percent: float | None) -> list[int]:
    """The world model's training episodes (its held-out ones judge it), or the best `top_percent`% of them by
    return (ldt.data.windows.top_episodes, as `ldt train --top-percent` picks)."""
    from ldt.data.windows import top_episodes

    train_eps = sorted(set(np.unique(episodes.episode_index).tolist()) - set(holdout))
    if top_percent is None:
        return train_eps
    keep = np.isin(episodes.episode_index, train_eps)
    return sorted(int(e) for e in top_episodes(episodes.episode_index[keep], episodes.returns_to_go[keep], top_percent))


def imagine(world_model: str, policies: list[str], out: Path, segments: int = 64, horizon: int = 100,
            seed: int = 0, keep_all: bool = False, uncertainty_stop: bool = True, pessimism: float = 1.0,
            target_return: float | None = None, noise: float = 0.0, top_percent: float | None = None) -> dict:
    """Imagined segments from `segments` dreams (shared round-robin among `policies`) written to `out`."""
    from ldt.data.transitions import Transitions
    from ldt.data.windows import LatentEpisodes

    from ldt.cards.datasets import write_imagined_card
    from ldt.core.atomic import atomic_dir
    from ldt.data.contracts import read_ldt_meta
    from ldt.core.runs import refuse_existing, write_marker

    if not policies:
        raise UsageError("imagine needs at least one --policy to drive the dreams")
    out = Path(out)
    refuse_existing(out)  # before any work (ldt.core.runs)
    t0 = time.process_time()
    wm, wm_root = load_world_model(world_model)
    episodes = LatentEpisodes.load(wm.config.dataset["repo_id"])
    data = Transitions.from_episodes(episodes)
    train_eps = _start_episodes(episodes, wm.config.holdout_episodes or [], top_percent)
    rng = np.random.default_rng(seed)
    r_scale = float(data.r.std()) or 1.0
    kept, tried, gains = [], 0, []
    seeds = dict(zip(episodes.episode_index.tolist(), episodes.seeds.tolist()))
    for index, spec in enumerate(policies):
        n = segments // len(policies) + (index < segments % len(policies))
        if n == 0:
            continue
        eps, offsets = branch_points(data, train_eps, n, int(wm.config.history), rng)
        policy = dreaming_policy(spec, wm, target_return)
        steps, terminated = _dream(wm, data, policy, eps, offsets, horizon, noise, uncertainty_stop, rng)
        for e, off, st, term in zip(eps, offsets, steps, terminated):
            tried += 1
            first = int(data.rows_of([e])[0])
            span = min(len(st), int(data.end[first]) - first - int(off))  # the steps both really and dreamt ran
            real = float(data.r[first + off:first + off + span].sum())
            dreamt = sum(s[2] for s in st[:span]) - pessimism * r_scale * sum(s[3] for s in st[:span])
            gains.append(dreamt - real)
            if keep_all or dreamt > real:
                kept.append(_segment(data, e, int(off), st, term, index, int(seeds[e])))
    record = {"world_model": {"repo_id": str(world_model), "path": str(wm_root)}, "policies": list(policies),
              "filter": not keep_all, "pessimism": pessimism, "uncertainty_stop": uncertainty_stop,
              "horizon": horizon, "noise": noise, "target_return": target_return, "seed": seed,
              "top_percent": top_percent, "start_episodes": len(train_eps),
              "tried": tried, "kept": len(kept)}
    meta = {"imagined": record, "encoder": dict(episodes.meta.get("encoder") or {}),
            "source": episodes.record(),
            "policies": [{"index": i, "spec": p} for i, p in enumerate(policies)],
            "fps": int(episodes.meta.get("fps") or episodes.info.get("fps") or 50)}
    with atomic_dir(out, create=False) as tmp:  # a kill never leaves half a dataset
        info = write_imagined_dataset(tmp, kept, episodes.latent_dim, meta["fps"], meta)
        write_imagined_card(tmp, f"local/{out.name}", read_ldt_meta(tmp), info)
        write_marker(tmp, "imagine")
    return {**info, "tried": tried, "kept": len(kept), "mean_gain": float(np.mean(gains)) if gains else None,
            "cpu_seconds": round(time.process_time() - t0, 1)}


__all__ = ["imagine"]
