"""`ldt collect`: roll out a mixture of behaviour policies into a raw LeRobotDataset v3.0.

Crash safety. lerobot cannot read a dataset before `finalize()`, so nothing is ever appended to the
published dataset in place. Each episode is written as its own small finalized dataset under
`OUT.parts/ep-NNNNNN` (to a temporary name first, then renamed: it exists whole or not at all).
Every few episodes the published `OUT` and the finished parts are merged with lerobot's
`aggregate_datasets` into a new folder that then replaces `OUT` by rename. A `kill -9` at any point
leaves `OUT` as the last merged dataset (whole episodes only) and the newer episodes in `OUT.parts`;
`--resume` merges those and collects the rest. Episode i always gets seed `seeds[i]` and policy
`i % P`, so a resumed run draws exactly the episodes an uninterrupted one would.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import shutil
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ldt.argtypes import nonneg_int, positive_int
from ldt.errors import UsageError as CliError  # library code does not import the CLI
from ldt.contracts import (
    COLLECT_FEATURES,
    LDT_META,
    RAW_IMAGE_KEY,
    STATE_KEY,
    ROBOT_TYPE,
    TASK,
    ContractError,
    base_meta,
    check_features,
    check_ldt_dataset,
    return_to_go,
    write_ldt_meta,
)
from ldt.env import FPS, add_renderer_argument, car_telemetry, make_env, meta_renderer, renderer_from_args
from ldt.engine import add_engine_arguments, engine_options
from ldt.diskfull import guard
from ldt.locks import publishing
from ldt.runs import claim, write_marker

# Chosen by scripts/video_fidelity.py: H.264 4:4:4 at crf 10 keeps the 64x64 grayscale model input at
# ~49 dB (lerobot's default AV1 4:2:0 crf 30 gives ~41.5 dB there, 31.8 dB at 96x96 RGB) in fewer bytes.
VIDEO_CODEC = {"vcodec": "h264", "pix_fmt": "yuv444p", "crf": 10, "g": 2, "preset": "medium"}
SEED_HIGH = 2**31 - 1


def video_encoder():
    from lerobot.configs.video import RGBEncoderConfig

    return RGBEncoderConfig(**VIDEO_CODEC)


def draw_seeds(seed: int, n: int) -> list[int]:
    """n distinct env seeds drawn from `seed`; a longer list extends a shorter one (resume)."""
    rng = np.random.default_rng(seed)
    out: list[int] = []
    seen: set[int] = set()
    while len(out) < n:
        s = int(rng.integers(0, SEED_HIGH))
        if s not in seen:
            seen.add(s)
            out.append(s)
    return out


@dataclass
class EpisodeResult:
    index: int  # position in the collection plan
    seed: int
    policy_index: int
    ret: float
    frames: int
    seconds: float


def run_episode(env, policy, seed: int) -> dict[str, np.ndarray]:
    """One episode; returns the frame at every step and what followed it, in contract dtypes."""
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    frames, states, actions, rewards = [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        states.append(car_telemetry(env))  # the car at t, as frame t shows it
        action = policy.act(obs, env)  # float32 (3,): stored exactly as the env receives it
        frames.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        policy.observe(float(reward))
        rewards.append(reward)
    n = len(rewards)
    done = np.zeros((n, 1), dtype=bool)
    done[-1] = True
    trunc = np.zeros((n, 1), dtype=bool)
    trunc[-1] = bool(truncated and not terminated)
    rewards_arr = np.asarray(rewards, dtype=np.float32).reshape(n, 1)
    return {
        RAW_IMAGE_KEY: np.stack(frames),
        STATE_KEY: np.stack(states),
        "action": np.stack(actions).astype(np.float32),
        "next.reward": rewards_arr,
        "next.done": done,
        "next.truncated": trunc,
        "return_to_go": return_to_go(np.asarray(rewards, dtype=np.float64)).reshape(n, 1),
        "return": float(np.sum(np.asarray(rewards, dtype=np.float64))),
    }


def quiet_writers() -> None:
    """Silence per-episode encoder statistics and per-row progress bars: the collect bar says it all."""
    import ctypes

    import av
    import datasets

    av.logging.set_level(None)
    # lerobot restores FFmpeg's own log callback around encoding, which prints libx264's statistics
    # at INFO; FFmpeg's global level (not exposed by PyAV) is what that callback obeys.
    for lib in Path(av.__file__).parent.parent.glob("av.libs/libavutil*.so*"):
        ctypes.CDLL(str(lib)).av_log_set_level(16)  # AV_LOG_ERROR
    datasets.disable_progress_bars()


@contextlib.contextmanager
def skip_noop_image_embedding(features: dict):
    """Within: lerobot's save_episode skips `embed_images`, where it provably changes nothing.

    `embed_images` runs a per-row `datasets.map(embed_table_storage)` over every episode (~30% of an
    episode's write, profiled: ~1.4 CPU s per 1000 frames) that only rewrites `image`-dtype columns;
    ldt's frames are video, so with no image feature the table written is the same (tests/test_collect.py
    checks the parquet is identical). Anything else keeps lerobot's own function.
    """
    from lerobot.datasets import dataset_writer

    if any(f["dtype"] == "image" for f in features.values()) or not hasattr(dataset_writer, "embed_images"):
        yield
        return
    real = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = real


def write_episode_dataset(root: Path, episode: dict[str, np.ndarray], seed: int, policy_index: int,
                          fast_write: bool = True) -> None:
    """One episode as a finalized LeRobotDataset at `root` (which must not exist)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    quiet_writers()
    ds = LeRobotDataset.create(
        repo_id=f"ldt/{root.name}", fps=FPS, features=COLLECT_FEATURES, root=root, robot_type=ROBOT_TYPE,
        use_videos=True, rgb_encoder=video_encoder(),
        # lerobot's batch path (frames to PNG, encoded at save_episode) over its streaming encoder: the
        # streaming one updates quantile stats with every frame's pixels (profiled: ~1.4 CPU s per 1000
        # frames, more than encoding them), the batch one from a sample; the video is the same codec,
        # and the W worker processes, not threads, are what keep the cores busy
        streaming_encoding=False, image_writer_processes=0, image_writer_threads=0,
    )
    seed_arr = np.array([seed], dtype=np.int64)
    pol_arr = np.array([policy_index], dtype=np.int64)
    for t in range(len(episode["action"])):
        ds.add_frame({
            RAW_IMAGE_KEY: episode[RAW_IMAGE_KEY][t],
            STATE_KEY: episode[STATE_KEY][t],
            "action": episode["action"][t],
            "next.reward": episode["next.reward"][t],
            "next.done": episode["next.done"][t],
            "next.truncated": episode["next.truncated"][t],
            "return_to_go": episode["return_to_go"][t],
            "seed": seed_arr,
            "policy_index": pol_arr,
            "task": TASK,
        })
    with skip_noop_image_embedding(COLLECT_FEATURES) if fast_write else contextlib.nullcontext():
        ds.save_episode()
    ds.finalize()


class _Worker:
    """Per-process state: the env and the policies, built once and reused across episodes."""

    env = None
    policies: list = []
    parts: Path | None = None


def _worker_init(specs: list[str], max_steps: int | None, fast_env: bool, parts: str) -> None:
    import torch

    torch.set_num_threads(1)  # W processes share the cores; one thread each avoids oversubscription
    from ldt.policies import make_policy

    _Worker.env = make_env(fast=fast_env, max_episode_steps=max_steps)
    _Worker.policies = [make_policy(s) for s in specs]
    _Worker.parts = Path(parts)


def _collect_one(task: tuple[int, int, int]) -> EpisodeResult:
    index, seed, policy_index = task
    t0 = time.perf_counter()
    episode = run_episode(_Worker.env, _Worker.policies[policy_index], seed)
    final = _Worker.parts / f"ep-{index:06d}"
    tmp = _Worker.parts / f".tmp-ep-{index:06d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    write_episode_dataset(tmp, episode, seed, policy_index)
    tmp.rename(final)  # atomic: the part exists whole or not at all
    return EpisodeResult(index, seed, policy_index, episode["return"], len(episode["action"]),
                         time.perf_counter() - t0)


# ---------------------------------------------------------------- published dataset bookkeeping


def episode_summary(root: Path) -> list[dict]:
    """Per episode: index, seed, policy_index, frames, return (ldt.cards reads them for the card too)."""
    from ldt.cards import episode_summary as summary

    return summary(root)


def _features_of(root: Path) -> dict:
    info = json.loads((root / "meta" / "info.json").read_text())
    return info["features"]


def _is_dataset(root: Path) -> bool:
    return (root / "meta" / "info.json").exists()


def _collected_by_ldt(root: Path) -> bool:
    """A dataset `ldt collect` wrote before run markers existed (its meta/ldt.json records the plan)."""
    try:
        return _is_dataset(root) and "collection" in json.loads((root / LDT_META).read_text())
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


def check_same_features(root: Path) -> None:
    """A resumed dataset must have been written with exactly the features collect writes now."""
    feats = _features_of(root)
    try:
        # no optional features here: episodes with and without observation.state cannot be merged
        check_features(feats, COLLECT_FEATURES, str(root))
    except ContractError as err:
        raise ContractError(f"{root} was written with other features: {str(err).split(': ', 1)[1]}") from None
    extra = set(feats) - set(COLLECT_FEATURES) - {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    if extra:
        raise ContractError(f"{root} was written with other features: unexpected {sorted(extra)}")


def recover_swap(out: Path) -> None:
    """Finish or undo a publish that a crash interrupted between its two renames."""
    old = out.with_name(out.name + ".old")
    if old.exists():
        if out.exists():
            shutil.rmtree(old)
        else:
            old.rename(out)
    for stale in out.parent.glob(out.name + ".publish-*"):
        shutil.rmtree(stale, ignore_errors=True)


def publish(out: Path, parts: Path, meta: dict, repo_id: str, pattern: str = "ep-*") -> int:
    """Merge OUT and the finished parts into a new dataset and swap it in; returns episodes published."""
    from lerobot.datasets.aggregate import aggregate_datasets

    from ldt.cards import write_raw_card

    part_dirs = sorted(p for p in parts.glob(pattern) if p.is_dir())  # shards too (ldt.collect_shards)
    if not part_dirs:
        return 0
    sources = ([out] if _is_dataset(out) else []) + part_dirs
    staging = out.with_name(f"{out.name}.publish-{os.getpid()}")
    if staging.exists():
        shutil.rmtree(staging)
    # a full disk mid-merge: one line, the half-merged copy removed; OUT and the parts stay for --resume
    with guard(out, staging, kept=f"the published {out.name} and the pending episodes are kept"):
        aggregate_datasets(repo_ids=[f"ldt/{p.name}" for p in sources], aggr_repo_id=repo_id,
                           roots=sources, aggr_root=staging)
        write_ldt_meta(staging, meta)
        write_marker(staging, "collect")  # the published folder stays owned by collect (ldt.runs)
        write_raw_card(staging, repo_id, meta, episode_summary(staging))
    old = out.with_name(out.name + ".old")
    with publishing(out):  # readers of OUT (ldt.locks) finish loading the old copy first; none sees a mix
        if out.exists():
            out.rename(old)
        staging.rename(out)
    if old.exists():
        shutil.rmtree(old)
    for p in part_dirs:  # only now: until the swap, the parts were the only copy
        shutil.rmtree(p)
    return len(part_dirs)


# ---------------------------------------------------------------- the verb


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", action="append", default=[], metavar="SPEC",
                        help="behaviour policy (repeatable): random, pursuit:skill=S, ppo:PATH, ppo-lstm:PATH")
    parser.add_argument("--episodes", type=positive_int, required=True, help="total episodes, shared among the policies")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    parser.add_argument("--workers", type=positive_int, default=1, help="episodes in parallel processes")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="draws the distinct env seed of every episode")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="cut episodes at T steps (next.truncated)")
    parser.add_argument("--resume", action="store_true", help="complete an interrupted or shorter collection")
    add_renderer_argument(parser)  # recorded in meta/ldt.json; --resume refuses another
    parser.add_argument("--repo-id", default=None, help="dataset repo id written in the metadata and card")
    parser.add_argument("--publish-every", type=positive_int, default=5,
                        help="merge finished episodes into OUT once this many, and as many as OUT holds, "
                             "are pending (a crash loses none either way)")
    add_engine_arguments(parser)  # --executor/--tasks: episode shards as datatrove tasks (ldt.collect_shards)


def _check_args(args) -> None:
    from ldt.policies import PolicySpecError, validate_spec

    if args.episodes <= 0:
        raise CliError(f"--episodes must be positive, got {args.episodes}")
    if args.workers <= 0:
        raise CliError(f"--workers must be positive, got {args.workers}")
    if args.max_steps is not None and args.max_steps <= 0:
        raise CliError(f"--max-steps must be positive, got {args.max_steps}")
    if args.publish_every <= 0:
        raise CliError(f"--publish-every must be positive, got {args.publish_every}")
    for spec in args.policy:
        try:
            validate_spec(spec)
        except PolicySpecError as err:
            raise CliError(str(err)) from None


def _resumed_plan(args, out: Path, parts: Path) -> tuple[dict | None, list[str]]:
    """(the collection being resumed's meta or plan, or None; the policy specs to collect with), after
    refusing a resume whose policies, seed, renderer, max steps or episode count would change the plan."""
    existing = _is_dataset(out)
    prior = None
    if args.resume and (existing or parts.exists()):
        try:
            if existing:
                check_same_features(out)
                prior = check_ldt_dataset(out, "raw")
            elif (parts / "plan.json").exists():
                prior = json.loads((parts / "plan.json").read_text())
        except ContractError as err:
            raise CliError(str(err)) from None
    specs = list(args.policy)
    if prior is not None:
        prior_specs = [p["spec"] for p in prior["policies"]]
        if specs and specs != prior_specs:
            raise CliError(f"--policy {specs} differs from the dataset's policies {prior_specs}; "
                           "resume with the same policies (or none, to reuse them)")
        specs = prior_specs
        if prior.get("collection", {}).get("seed", args.seed) != args.seed:
            raise CliError(f"--seed {args.seed} differs from the dataset's seed {prior['collection']['seed']}")
        if meta_renderer(prior) != renderer_from_args(args):  # one dataset, one renderer's pixels
            raise CliError(f"--renderer {renderer_from_args(args)} differs from the dataset's renderer "
                           f"{meta_renderer(prior)}; resume with --renderer {meta_renderer(prior)}")
        if prior.get("collection", {}).get("max_steps") != args.max_steps:
            raise CliError(f"--max-steps {args.max_steps} differs from the dataset's "
                           f"{prior['collection'].get('max_steps')}")
        planned = _planned_episodes(out, parts)
        if args.episodes < planned:  # a shrunk plan would drop finished episodes: refused before any is touched
            raise CliError(f"--episodes {args.episodes} is fewer than the {planned} this collection planned; "
                           f"--resume never deletes an episode (give --episodes {planned} or more)")
    return prior, specs


def run(args) -> int:
    _check_args(args)
    opts = engine_options(args)
    out: Path = args.out.resolve()
    parts = out.with_name(out.name + ".parts")
    recover_swap(out)
    if not args.resume and any(parts.glob("ep-*")):
        raise CliError(f"{parts} holds finished episodes of an interrupted collection; pass --resume to "
                       "complete it (or choose another --out)")
    # --out is owned (ldt.runs): a folder collect did not make is refused before anything is touched
    claim(out, "collect", args.resume, resumable=lambda d: _is_dataset(d) or (parts / "plan.json").is_file(),
          legacy=_collected_by_ldt)
    prior, specs = _resumed_plan(args, out, parts)
    if not specs:
        raise CliError("give at least one --policy SPEC")

    from ldt.policies import PolicySpecError, make_policy

    try:  # load every policy once here, so a bad checkpoint fails before any episode runs
        described = [make_policy(s).describe() for s in specs]
    except (PolicySpecError, FileNotFoundError) as err:
        raise CliError(str(err)) from None
    repo_id = args.repo_id or (prior or {}).get("repo_id") or f"local/{out.name}"
    meta = _plan_meta(args, described, repo_id)

    seeds = draw_seeds(args.seed, args.episodes)
    if opts.sharded:
        return _collect_sharded(opts, out, parts, meta, specs, seeds, args, repo_id)
    parts.mkdir(parents=True, exist_ok=True)
    (parts / "plan.json").write_text(json.dumps(meta, indent=2))
    for stale in parts.glob(".tmp-ep-*"):  # an episode a crash cut short: redone below
        shutil.rmtree(stale, ignore_errors=True)
    published = {e["seed"] for e in episode_summary(out)} if _is_dataset(out) else set()
    done_parts = set()
    for p in parts.glob("ep-*"):
        i = int(p.name.split("-")[1])
        if i >= len(seeds) or seeds[i] in published:  # merged before a crash, or beyond a shrunk plan
            shutil.rmtree(p)
        else:
            done_parts.add(i)
    if published - set(seeds):
        raise CliError(f"{out} holds episodes whose seeds are not in this plan (--seed {args.seed}); "
                       "was it collected with another --seed?")
    todo = [(i, seeds[i], i % len(specs)) for i in range(args.episodes)
            if seeds[i] not in published and i not in done_parts]
    if not todo and not done_parts:
        print(f"{out}: already holds all {args.episodes} episodes")
        shutil.rmtree(parts, ignore_errors=True)
        return 0

    _collect(todo, specs, args, out, parts, meta, repo_id, n_before=len(published) + len(done_parts))
    publish(out, parts, meta, repo_id)
    shutil.rmtree(parts, ignore_errors=True)
    _report(out, meta["policies"])
    return 0


def _plan_meta(args, described: list[dict], repo_id: str) -> dict:
    """meta/ldt.json of this collection: the env and renderer, the policy table, the plan, the codec."""
    return {**base_meta("raw", fast_env=renderer_from_args(args)), "repo_id": repo_id,
            "policies": [{"index": i, **d} for i, d in enumerate(described)],
            "collection": {"seed": args.seed, "episodes": args.episodes, "max_steps": args.max_steps},
            "video": dict(VIDEO_CODEC)}


def _report(out: Path, policies: list[dict] | None = None) -> None:
    """Episodes and frames in OUT, and per behaviour policy when given its table."""
    summary = episode_summary(out)
    print(f"{out}: {len(summary)} episodes, {sum(e['frames'] for e in summary)} frames")
    for row in policy_table(summary, policies) if policies is not None else []:
        print(f"  [{row['index']}] {row['spec']}: {row['episodes']} episodes, "
              f"return {row['mean']:.1f} ± {row['std']:.1f}")


def _collect_sharded(opts, out: Path, parts: Path, meta: dict, specs, seeds, args, repo_id: str) -> int:
    from ldt.collect_shards import collect_sharded

    if _is_dataset(out) or any(parts.glob("ep-*")):
        raise CliError(f"{out} holds a collection already; --executor/--tasks write a new --out (extend this "
                       "one with --resume and neither flag)")
    if collect_sharded(opts, out, meta, specs, seeds, args.max_steps, renderer_from_args(args), repo_id):
        _report(out)
    return 0


def _collect(todo, specs, args, out: Path, parts: Path, meta: dict, repo_id: str, n_before: int) -> None:
    from tqdm import tqdm

    fast = renderer_from_args(args)  # a renderer's name (ldt.env.resolve_renderer)
    returns: dict[int, list[float]] = defaultdict(list)
    frames = 0
    t0 = time.perf_counter()
    since_publish, published = 0, n_before
    bar = tqdm(total=args.episodes, initial=n_before, desc="collect", unit="ep", dynamic_ncols=True)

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
        if not _is_dataset(out) or since_publish >= max(args.publish_every, published):
            publish(out, parts, meta, repo_id)
            published += since_publish
            since_publish = 0

    if args.workers == 1:
        _worker_init(specs, args.max_steps, fast, str(parts))
        for task in todo:
            on_result(_collect_one(task))
    else:
        # spawn: no forked torch / pygame state in the workers; an executor (unlike mp.Pool) raises
        # BrokenProcessPool when a worker dies instead of waiting forever for its episode
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                 initargs=(specs, args.max_steps, fast, str(parts))) as pool:
            for fut in as_completed([pool.submit(_collect_one, t) for t in todo]):
                on_result(fut.result())
    bar.close()


def policy_table(summary: list[dict], policies: list[dict]) -> list[dict]:
    """Episodes, frames and return mean ± std per behaviour policy: ldt.cards owns the card's table."""
    from ldt.cards import policy_rows

    return policy_rows(summary, policies)
