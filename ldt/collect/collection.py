"""A collection run: its plan (fresh or resumed), the rollouts (in-process or as shards) and the report."""

from __future__ import annotations

import json
import multiprocessing as mp
import shutil
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ldt.cards.datasets import episode_summary, policy_rows
from ldt.collect.parts import check_same_features, is_dataset, merge_parts
from ldt.collect.shards import collect_sharded
from ldt.data.contracts import LDT_META, ContractError, base_meta, check_ldt_dataset
from ldt.env.factory import renderer_from_args, renderer_of_meta
from ldt.core.errors import UsageError
from ldt.core import leader_bound
from ldt.collect.encoder import VIDEO_CODEC
from ldt.collect.recording import EpisodeResult, collect_one, worker_init



def collected_by_ldt(root: Path) -> bool:
    """A dataset `ldt collect` wrote before run markers existed (its meta/ldt.json records the plan)."""
    try:
        return is_dataset(root) and "collection" in json.loads((root / LDT_META).read_text())
    except (OSError, ValueError, TypeError):
        return False


def _planned_episodes(out: Path, parts: Path) -> int:
    """The largest --episodes any run of this collection planned (published metadata or the pending plan)."""
    planned = 0
    for path in (out / LDT_META, parts / "plan.json"):
        try:
            planned = max(planned, int(json.loads(path.read_text())["collection"]["episodes"]))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return planned


def resumed_plan(args, out: Path, parts: Path) -> tuple[dict | None, list[str]]:
    """(the collection being resumed's meta or plan, or None; the policy specs to collect with), after
    refusing a resume whose policies, seed, renderer, max steps or episode count would change the plan."""
    existing = is_dataset(out)
    prior = None
    if args.resume and (existing or parts.exists()):
        try:
            if existing:
                check_same_features(out)
                prior = check_ldt_dataset(out, "raw")
            elif (parts / "plan.json").exists():
                prior = json.loads((parts / "plan.json").read_text())
        except ContractError as err:
            raise UsageError(str(err)) from None
    specs = list(args.behaviour)
    if prior is not None:
        prior_specs = [p["spec"] for p in prior["policies"]]
        if specs and specs != prior_specs:
            raise UsageError(f"--behaviour {specs} differs from the dataset's policies {prior_specs}; "
                           "resume with the same policies (or none, to reuse them)")
        specs = prior_specs
        if prior.get("collection", {}).get("seed", args.seed) != args.seed:
            raise UsageError(f"--seed {args.seed} differs from the dataset's seed {prior['collection']['seed']}")
        prior_renderer = renderer_of_meta(prior, str(out / LDT_META))
        if prior_renderer != renderer_from_args(args):  # one dataset, one renderer's pixels
            raise UsageError(f"--renderer {renderer_from_args(args)} differs from the dataset's renderer "
                             f"{prior_renderer}; resume with --renderer {prior_renderer}")
        if prior.get("collection", {}).get("max_steps") != args.max_steps:
            raise UsageError(f"--max-steps {args.max_steps} differs from the dataset's "
                           f"{prior['collection'].get('max_steps')}")
        planned = _planned_episodes(out, parts)
        if args.episodes < planned:  # a shrunk plan would drop finished episodes: refused before any is touched
            raise UsageError(f"--episodes {args.episodes} is fewer than the {planned} this collection planned; "
                           f"--resume never deletes an episode (give --episodes {planned} or more)")
    return prior, specs


def plan_meta(args, described: list[dict], repo_id: str) -> dict:
    """meta/ldt.json of this collection: the env and renderer, the policy table, the plan, the codec."""
    return {**base_meta("raw", renderer=renderer_from_args(args)), "repo_id": repo_id,
            "policies": [{"index": i, **d} for i, d in enumerate(described)],
            "collection": {"seed": args.seed, "episodes": args.episodes, "max_steps": args.max_steps},
            "video": dict(VIDEO_CODEC)}


def report(out: Path, policies: list[dict] | None = None) -> None:
    """Episodes and frames in OUT, and per behaviour policy when given its table."""
    summary = episode_summary(out)
    print(f"{out}: {len(summary)} episodes, {sum(e['frames'] for e in summary)} frames")
    for row in policy_rows(summary, policies) if policies is not None else []:
        ret = f"return {row['mean']:.1f} ± {row['std']:.1f}" if row["episodes"] else "no episode (no return)"
        print(f"  [{row['index']}] {row['spec']}: {row['episodes']} episodes, {ret}")


def collect_in_shards(opts, out: Path, parts: Path, meta: dict, specs, seeds, args, repo_id: str) -> int:
    if is_dataset(out) or any(parts.glob("ep-*")):
        raise UsageError(f"{out} holds a collection already; --executor/--tasks write a new --out (extend this "
                       "one with --resume and neither flag)")
    if collect_sharded(opts, out, meta, specs, seeds, args.max_steps, renderer_from_args(args), repo_id):
        report(out)
    return 0


def collect_episodes(todo, specs, args, out: Path, parts: Path, meta: dict, repo_id: str, n_before: int) -> None:
    from ldt.core.progress import progress_bar  # lazy: only the in-process path draws a bar

    renderer = renderer_from_args(args)
    returns: dict[int, list[float]] = defaultdict(list)
    frames = 0
    t0 = time.perf_counter()
    since_publish, published = 0, n_before
    bar = progress_bar(total=args.episodes, initial=n_before, desc="collect", unit="ep", dynamic_ncols=True)

    def on_result(res: EpisodeResult) -> None:
        nonlocal frames, since_publish, published
        returns[res.policy_index].append(res.ret)
        frames += res.frames
        since_publish += 1
        bar.update(1)
        fps = frames / max(time.perf_counter() - t0, 1e-9)
        per_policy = " ".join(f"p{k}={np.mean(v):.0f}" for k, v in sorted(returns.items()))
        bar.set_postfix_str(f"{fps:.0f} frames/s | mean return {per_policy}")
        # the first episode is published at once, so a crash never leaves OUT without a dataset; then
        # only once the pending parts are as many as OUT holds (or --publish-every, if more): each
        # publish copies OUT whole, so this keeps the total copying linear in the episodes (profiled:
        # fixed intervals copied 60 episodes ~6.5 times over)
        if not is_dataset(out) or since_publish >= max(args.publish_every, published):
            merge_parts(out, parts, meta, repo_id)
            published += since_publish
            since_publish = 0

    if args.workers == 1:
        worker_init(specs, args.max_steps, renderer, str(parts))
        for task in todo:
            on_result(collect_one(task))
    else:
        # spawn: no forked torch / pygame state in the workers; an executor (unlike mp.Pool) raises
        # BrokenProcessPool when a worker dies instead of waiting forever for its episode
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"), initializer=leader_bound.initializer(worker_init),
                                 initargs=(specs, args.max_steps, renderer, str(parts))) as pool:
            for fut in as_completed([pool.submit(collect_one, t) for t in todo]):
                on_result(fut.result())
    bar.close()


def collect_in_process(args, out: Path, parts: Path, meta: dict, specs, seeds, repo_id: str) -> int:
    """The episodes `out` and its parts lack, rolled out here (or in a process pool), merged, then the report."""
    parts.mkdir(parents=True, exist_ok=True)
    (parts / "plan.json").write_text(json.dumps(meta, indent=2))
    for stale in parts.glob(".tmp-ep-*"):  # an episode a crash cut short: redone below
        shutil.rmtree(stale, ignore_errors=True)
    published = {e["seed"] for e in episode_summary(out)} if is_dataset(out) else set()
    done_parts = set()
    for p in parts.glob("ep-*"):
        i = int(p.name.split("-")[1])
        if i >= len(seeds) or seeds[i] in published:  # merged before a crash, or beyond a shrunk plan
            shutil.rmtree(p)
        else:
            done_parts.add(i)
    if published - set(seeds):
        raise UsageError(f"{out} holds episodes whose seeds are not in this plan (--seed {args.seed}); "
                       "was it collected with another --seed?")
    todo = [(i, seeds[i], i % len(specs)) for i in range(args.episodes)
            if seeds[i] not in published and i not in done_parts]
    if not todo and not done_parts:
        print(f"{out}: already holds all {args.episodes} episodes")
        shutil.rmtree(parts, ignore_errors=True)
        return 0

    collect_episodes(todo, specs, args, out, parts, meta, repo_id, n_before=len(published) + len(done_parts))
    merge_parts(out, parts, meta, repo_id)
    shutil.rmtree(parts, ignore_errors=True)
    report(out, meta["policies"])
    return 0
