"""`ldt eval`: any policy in CarRacing over seeds disjoint from its training data: mean ± std return.

Each worker process steps `--envs-per-worker` environments in lockstep: one encoder call and one model call
per step serve all of them (a latent policy keeps one context per env, `LatentPolicy.act_batch`). Episodes
are independent (each env is reset with its own seed, each policy slot has its own state), so a
deterministic policy gives the same return per seed whatever the batch size or the number of workers.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ldt.argtypes import finite_float, nonneg_int, positive_int
from ldt.errors import UsageError as CliError  # library code does not import the CLI
from ldt.errors import OutputFolderError
from ldt.collect import draw_seeds
from ldt.env import FPS, add_renderer_argument, env_id, make_env, renderer_from_args, resolve_renderer
from ldt.runs import atomic_write_text, claim_file
from ldt.precision import add_precision_argument
from ldt.engine import EngineOptions, add_engine_arguments, engine_options

DEFAULT_EVAL_SEED = 1_000_003  # a base no collection default uses, so eval seeds are fresh by default
DEFAULT_ENVS_PER_WORKER = 16   # past ~16 the encoder's and the DT's per-frame cost stops falling (2-core CPU)


@dataclass
class EvalConfig:
    policy: str
    episodes: int = 10
    seed: int = DEFAULT_EVAL_SEED
    target_return: float | None = None
    workers: int = 1
    envs_per_worker: int = DEFAULT_ENVS_PER_WORKER  # envs stepped in lockstep per worker; 1 = one at a time
    precision: str = "auto"       # encoder + model inference: auto | fp32 | bf16 (ldt.precision)
    encoder: str | None = None    # a latent policy's encoder, instead of the one its config records (hash-checked)
    fast_env: bool | str = True  # a renderer's name, or the older flag (ldt.env.resolve_renderer)
    max_steps: int | None = None
    video_dir: Path | None = None
    video_episodes: int = 3  # rollouts saved under --video (the first ones)
    exclude_seeds: set[int] = field(default_factory=set)  # e.g. a dataset's seeds (reproduce)
    validation: bool = False  # a target search (ldt.select_target): its own validation seeds are allowed
    engine: EngineOptions | None = None  # --executor/--tasks: seed shards as datatrove tasks (ldt.eval_shards)
    out: Path | None = None  # eval.json: its shards are kept beside it across a kill


def _policy_kwargs(target_return: float | None, encoder: str | None = None, precision: str = "auto") -> dict:
    kwargs = {} if target_return is None else {"target_return": target_return}
    if encoder is not None:
        kwargs["encoder"] = encoder
    if precision != "auto":
        kwargs["precision"] = precision
    return kwargs


def training_seeds(policy, field: str = "train_seeds") -> set[int]:
    """Env seeds the policy was trained on (or, with field="val_seeds", tuned on), where it records them."""
    config = getattr(policy, "config", None)
    seeds = getattr(config, field, None) if config is not None else None
    return {int(s) for s in (seeds or [])}


def check_disjoint(eval_seeds: list[int], train_seeds: set[int], what: str) -> None:
    overlap = sorted(set(eval_seeds) & train_seeds)
    if overlap:
        raise CliError(f"{len(overlap)} evaluation seed(s) are in {what} (e.g. {overlap[:3]}); "
                       "choose another --seed")


# ---- the lockstep loop ----------------------------------------------------------------------------------

class _Slots:
    """B concurrent episodes of one policy: `reset(i, env, seed)`, `act(slots, obs, envs)`, `observe(slots, r)`.

    A policy with batched inference (`start_batch`, e.g. LatentPolicy) serves every slot in one call; any
    other gets an independent copy per slot, called one by one (lockstep then only interleaves the episodes).
    """

    def __init__(self, policy, n: int):
        self.batched = hasattr(policy, "start_batch")
        if self.batched:
            policy.start_batch(n)
            self.policy = policy
        else:
            self.copies = [policy] + [copy.deepcopy(policy) for _ in range(n - 1)]

    def reset(self, i: int, env, seed: int) -> None:
        if self.batched:
            self.policy.reset_slot(i)
        else:
            self.copies[i].reset(env, seed)

    def act(self, slots: list[int], obs: list[np.ndarray], envs: list) -> list[np.ndarray]:
        if self.batched:
            return list(self.policy.act_batch(slots, np.stack(obs), envs))
        return [self.copies[i].act(o, env) for i, o, env in zip(slots, obs, envs)]

    def observe(self, slots: list[int], rewards: list[float]) -> None:
        if self.batched:
            self.policy.observe_batch(slots, rewards)
        else:
            for i, r in zip(slots, rewards):
                self.copies[i].observe(r)


def lockstep_capacity(policy) -> int | None:
    """The most episodes `policy` may run side by side: None (any number), or 1 for a policy that draws from
    a process-global RNG (SB3 samples from torch's), whose episodes would steal each other's draws."""
    return 1 if getattr(policy, "uses_global_rng", False) else None


def run_lockstep(envs: list, policy, jobs: list[tuple[int, str | None]], record_actions: bool = False,
                 on_result=None) -> list[dict]:
    """Run the episodes `jobs` ((seed, video path or None), ...) on `envs` stepped in lockstep.

    A finished episode's env starts the next job at once. Returns one result per job, in job order:
    {"seed", "return", "length", "seconds"} (seconds: the episode's wall time, shared with its batch), plus
    "actions" (T, 3) float32 with `record_actions`. `on_result(result)` is called as each episode ends.
    """
    n = min(len(envs), len(jobs))
    slots = _Slots(policy, n)
    queue = list(enumerate(jobs))[::-1]  # popped from the end: job order
    results: list[dict | None] = [None] * len(jobs)
    job_of, obs, rewards, frames, started = [None] * n, [None] * n, [[] for _ in range(n)], [None] * n, [0.0] * n
    taken: list[list] = [[] for _ in range(n)]

    def start(i: int) -> bool:
        if not queue:
            job_of[i] = None
            return False
        k, (seed, video) = queue.pop()
        job_of[i], rewards[i], taken[i], started[i] = k, [], [], time.perf_counter()
        frames[i] = [] if video else None
        obs[i], _ = envs[i].reset(seed=seed)
        slots.reset(i, envs[i], seed)
        return True

    active = [i for i in range(n) if start(i)]
    while active:
        actions = slots.act(active, [obs[i] for i in active], [envs[i] for i in active])
        step_rewards, finished = [], []
        for i, action in zip(active, actions):
            if frames[i] is not None:
                frames[i].append(obs[i])
            obs[i], reward, terminated, truncated, _ = envs[i].step(action)
            rewards[i].append(reward)
            if record_actions:
                taken[i].append(action)
            step_rewards.append(float(reward))
            if terminated or truncated:
                finished.append(i)
        slots.observe(active, step_rewards)
        for i in finished:
            k = job_of[i]
            seed, video = jobs[k]
            if video:
                write_video(Path(video), np.stack(frames[i]))
            results[k] = {"seed": seed, "return": float(np.sum(np.asarray(rewards[i], dtype=np.float64))),
                          "length": len(rewards[i]), "seconds": time.perf_counter() - started[i]}
            if record_actions:
                results[k]["actions"] = np.stack(taken[i]).astype(np.float32)
            if on_result is not None:
                on_result(results[k])
            if not start(i):
                active.remove(i)
    return results  # type: ignore[return-value]


class _Worker:
    envs: list = []
    policy = None


def _worker_init(spec: str, kwargs: dict, fast_env: bool, max_steps: int | None, n_envs: int) -> None:
    import torch

    # batched inference is still small matrices: extra threads per worker only add synchronisation
    torch.set_num_threads(1)
    from ldt.policies import make_policy

    _Worker.policy = make_policy(spec, **kwargs)
    _Worker.envs = [make_env(fast=fast_env, max_episode_steps=max_steps) for _ in range(n_envs)]


def _eval_chunk(jobs: list[tuple[int, str | None]]) -> list[dict]:
    return run_lockstep(_Worker.envs, _Worker.policy, jobs)


def _chunks(jobs: list, workers: int, per_worker: int) -> list[list]:
    """Jobs split into equal chunks of at most `per_worker`, a multiple of `workers` of them where possible."""
    rounds = math.ceil(len(jobs) / (workers * per_worker))
    size = max(1, math.ceil(len(jobs) / (workers * rounds)))
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


def write_video(path: Path, frames: np.ndarray) -> None:
    """Frames (T, 96, 96, 3) uint8 -> an H.264 mp4 any player opens (upscaled 4x for viewing)."""
    import av
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("h264", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = 384, 384, "yuv420p"
        for f in frames:
            big = cv2.resize(f, (384, 384), interpolation=cv2.INTER_NEAREST)
            for packet in stream.encode(av.VideoFrame.from_ndarray(big, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def plot_returns(path: Path, returns: list[float], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.hist(returns, bins=min(20, max(5, len(returns) // 2)), color="#4477aa", edgecolor="white")
    ax.axvline(np.mean(returns), color="#cc3311", label=f"mean {np.mean(returns):.1f}")
    ax.set_xlabel("episode return")
    ax.set_ylabel("episodes")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def load_eval_policy(cfg: EvalConfig):
    """The policy of `cfg`, loaded in this process; a bad spec, checkpoint or --encoder is a one-line error."""
    from ldt.errors import LdtError
    from ldt.policies import PolicySpecError, make_policy

    try:  # load once here: a bad spec or checkpoint fails before any worker starts
        policy = make_policy(cfg.policy, **_policy_kwargs(cfg.target_return, cfg.encoder, cfg.precision))
    except LdtError:
        raise
    except (PolicySpecError, FileNotFoundError) as err:
        raise CliError(str(err)) from None
    if cfg.encoder is not None and not hasattr(policy, "encoder"):
        raise CliError(f"--encoder applies to latent policy checkpoints; {cfg.policy!r} is not one")
    return policy


def evaluate(cfg: EvalConfig) -> dict:
    """Run the episodes (in worker processes when cfg.workers > 1) and return the results dict."""
    from tqdm import tqdm

    if cfg.episodes <= 0:
        raise CliError(f"--episodes must be positive, got {cfg.episodes}")
    if cfg.workers <= 0:
        raise CliError(f"--workers must be positive, got {cfg.workers}")
    if cfg.envs_per_worker <= 0:
        raise CliError(f"--envs-per-worker must be positive, got {cfg.envs_per_worker}")
    seeds = draw_seeds(cfg.seed, cfg.episodes)
    policy = load_eval_policy(cfg)
    check_disjoint(seeds, training_seeds(policy), f"the training data of {cfg.policy}")
    if not cfg.validation:
        check_disjoint(seeds, training_seeds(policy, "val_seeds"),
                       f"the validation seeds {cfg.policy}'s target return was chosen on")
    check_disjoint(seeds, cfg.exclude_seeds, "the excluded (dataset) seeds")
    jobs = [(s, str(cfg.video_dir / f"episode_{k:03d}_seed{s}.mp4")
             if cfg.video_dir and k < cfg.video_episodes else None) for k, s in enumerate(seeds)]
    per_worker = min(cfg.envs_per_worker, lockstep_capacity(policy) or cfg.envs_per_worker)
    workers = min(cfg.workers, len(jobs))
    results: list[dict] = []
    bar = tqdm(total=len(jobs), desc=f"eval {cfg.policy}", unit="ep", dynamic_ncols=True)

    def done(chunk: list[dict]) -> None:
        results.extend(chunk)
        bar.update(len(chunk))
        bar.set_postfix_str(f"mean return {np.mean([r['return'] for r in results]):.1f}")

    t0 = time.perf_counter()
    pool = None
    try:
        if cfg.engine is not None and cfg.engine.sharded:
            n_envs = min(per_worker, len(jobs))
            sharded = _eval_sharded(cfg, jobs, per_worker)
            if sharded is None:
                return {"submitted": True}  # to Slurm: the same command, rerun, merges
            done(sharded)
        elif workers == 1:
            import torch

            # small-matrix inference each step: extra threads only add synchronisation (measured ~7x slower
            # with two busy processes of 2 threads on 2 cores)
            torch.set_num_threads(1)
            n_envs = min(per_worker, len(jobs))
            envs = [make_env(fast=cfg.fast_env, max_episode_steps=cfg.max_steps) for _ in range(n_envs)]
            run_lockstep(envs, policy, jobs, on_result=lambda r: done([r]))
            for env in envs:
                env.close()
        else:
            chunks = _chunks(jobs, workers, per_worker)
            n_envs = max(len(c) for c in chunks)
            # an executor raises BrokenProcessPool if a worker dies, where mp.Pool would wait forever
            pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                       initargs=(cfg.policy, _policy_kwargs(cfg.target_return, cfg.encoder,
                                                                            cfg.precision),
                                                 cfg.fast_env, cfg.max_steps, n_envs))
            for chunk in pool.map(_eval_chunk, chunks):
                done(chunk)
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    wall = time.perf_counter() - t0
    order = {seed: k for k, (seed, _) in enumerate(jobs)}
    results.sort(key=lambda r: order[r["seed"]])  # episodes end out of order in lockstep; report in seed order
    returns = [float(r["return"]) for r in results]
    out = {
        "policy": cfg.policy,
        "episodes": len(returns),
        "returns": returns,
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "seeds": [int(r["seed"]) for r in results],
        "lengths": [int(r["length"]) for r in results],
        "env_id": env_id(cfg.fast_env),
        "renderer": resolve_renderer(cfg.fast_env),
        "max_steps": cfg.max_steps,
        "workers": workers,
        "envs_per_worker": n_envs,
        "seconds": wall,
    }
    if getattr(policy, "precision", None) is not None:
        out["precision"] = policy.precision
    if getattr(getattr(policy, "config", None), "model_type", None) == "dt":  # the return it was conditioned on
        out["target_return"] = float(policy.target_return)
    return out


def _eval_sharded(cfg: EvalConfig, jobs: list, per_worker: int) -> list[dict] | None:
    import shutil

    from ldt.eval_shards import EvalShard, eval_sharded, shards_folder

    shards, temporary = shards_folder(cfg.out)
    kwargs = _policy_kwargs(cfg.target_return, cfg.encoder, cfg.precision)
    shard = EvalShard(cfg.policy, kwargs, cfg.fast_env, cfg.max_steps, per_worker, jobs, str(shards))
    plan = {"policy": cfg.policy, "kwargs": kwargs, "jobs": jobs, "fast_env": cfg.fast_env,
            "max_steps": cfg.max_steps, "per_task_envs": per_worker}
    try:
        return eval_sharded(cfg.engine, shard, plan)
    finally:
        if temporary:
            shutil.rmtree(shards, ignore_errors=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help="random, pursuit:skill=S, ppo:PATH, ppo-lstm:PATH, "
                                                       "or a dt/bc checkpoint folder or Hub id")
    parser.add_argument("--episodes", type=positive_int, default=10)
    parser.add_argument("--seed", type=nonneg_int, default=DEFAULT_EVAL_SEED, help="draws the evaluation env seeds")
    parser.add_argument("--target-return", type=finite_float, default=None,
                        help="DT conditioning (default: from the best returns of its training data)")
    parser.add_argument("--encoder", default=None, metavar="ID_OR_DIR",
                        help="a latent policy's encoder (folder or Hub id) instead of the one its config.json "
                             "records; refused unless its content hash is the recorded one")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--envs-per-worker", type=int, default=DEFAULT_ENVS_PER_WORKER,
                        help="environments each worker steps in lockstep, batching the encoder and the policy "
                             f"across them; 1 = one episode at a time (default: {DEFAULT_ENVS_PER_WORKER})")
    add_precision_argument(parser)
    add_engine_arguments(parser)
    parser.add_argument("--max-steps", type=positive_int, default=None, help="cut episodes at T steps")
    parser.add_argument("--out", type=Path, default=None, help="results JSON (a return histogram PNG beside it)")
    parser.add_argument("--video", type=Path, default=None, help="folder for rollout videos")
    parser.add_argument("--video-episodes", type=nonneg_int, default=3, help="how many rollouts --video saves")
    add_renderer_argument(parser)  # recorded in eval.json
    parser.add_argument("--force", action="store_true",
                        help="overwrite an --out file that `ldt eval` did not write")


def run(args) -> int:
    cfg = EvalConfig(policy=args.policy, episodes=args.episodes, seed=args.seed,
                     target_return=args.target_return, workers=args.workers,
                     envs_per_worker=args.envs_per_worker, precision=args.precision, encoder=args.encoder,
                     fast_env=renderer_from_args(args), max_steps=args.max_steps, video_dir=args.video,
                     video_episodes=args.video_episodes, engine=engine_options(args), out=args.out)
    if args.max_steps is not None and args.max_steps <= 0:
        raise CliError(f"--max-steps must be positive, got {args.max_steps}")
    if args.out:  # refused before any episode runs: a folder, or a file eval did not write (ldt.runs)
        claim_file(args.out, "eval", args.force)
        png = args.out.with_suffix(".png")
        if png.exists() and not args.out.exists() and not args.force:
            raise OutputFolderError(f"--out {args.out}: would overwrite {png}, which `ldt eval` did not write "
                                    "(pass --force to overwrite)")
    res = evaluate(cfg)
    if res.get("submitted"):
        return 0
    print(f"{res['policy']}: {res['mean']:.1f} ± {res['std']:.1f} over {res['episodes']} episodes")
    from ldt.cards import record_eval_in_checkpoint

    record_eval_in_checkpoint(cfg.policy, res)  # a local checkpoint folder's card gets the model-index
    if args.out:
        atomic_write_text(args.out, json.dumps({**res, "ldt_kind": "eval"}, indent=2) + "\n")
        plot_returns(args.out.with_suffix(".png"), res["returns"], f"{res['policy']} ({res['episodes']} episodes)")
    return 0
