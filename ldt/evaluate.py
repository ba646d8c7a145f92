"""`ldt eval`: any policy in CarRacing over seeds disjoint from its training data: mean ± std return."""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ldt.cli import CliError
from ldt.collect import draw_seeds, run_episode
from ldt.env import FPS, env_id, make_env

DEFAULT_EVAL_SEED = 1_000_003  # a base no collection default uses, so eval seeds are fresh by default


@dataclass
class EvalConfig:
    policy: str
    episodes: int = 10
    seed: int = DEFAULT_EVAL_SEED
    target_return: float | None = None
    workers: int = 1
    fast_env: bool = True
    max_steps: int | None = None
    video_dir: Path | None = None
    video_episodes: int = 3  # rollouts saved under --video (the first ones)
    exclude_seeds: set[int] = field(default_factory=set)  # e.g. a dataset's seeds (reproduce)


def _policy_kwargs(target_return: float | None) -> dict:
    return {} if target_return is None else {"target_return": target_return}


def training_seeds(policy) -> set[int]:
    """Env seeds the policy was trained on, where it records them (dt/bc checkpoints do)."""
    config = getattr(policy, "config", None)
    seeds = getattr(config, "train_seeds", None) if config is not None else None
    return {int(s) for s in (seeds or [])}


def check_disjoint(eval_seeds: list[int], train_seeds: set[int], what: str) -> None:
    overlap = sorted(set(eval_seeds) & train_seeds)
    if overlap:
        raise CliError(f"{len(overlap)} evaluation seed(s) are in {what} (e.g. {overlap[:3]}); "
                       "choose another --seed")


class _Worker:
    env = None
    policy = None


def _worker_init(spec: str, target_return: float | None, fast_env: bool, max_steps: int | None) -> None:
    import torch

    torch.set_num_threads(1)
    from ldt.policies import make_policy

    _Worker.env = make_env(fast=fast_env, max_episode_steps=max_steps)
    _Worker.policy = make_policy(spec, **_policy_kwargs(target_return))


def _eval_one(job: tuple[int, str | None]) -> dict:
    seed, video_path = job
    t0 = time.perf_counter()
    ep = run_episode(_Worker.env, _Worker.policy, seed)
    if video_path:
        write_video(Path(video_path), ep["observation.image"])
    return {"seed": seed, "return": ep["return"], "length": len(ep["action"]),
            "seconds": time.perf_counter() - t0}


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


def evaluate(cfg: EvalConfig) -> dict:
    """Run the episodes (in worker processes when cfg.workers > 1) and return the results dict."""
    from tqdm import tqdm

    from ldt.policies import PolicySpecError, make_policy

    if cfg.episodes <= 0:
        raise CliError(f"--episodes must be positive, got {cfg.episodes}")
    if cfg.workers <= 0:
        raise CliError(f"--workers must be positive, got {cfg.workers}")
    seeds = draw_seeds(cfg.seed, cfg.episodes)
    try:  # load once here: a bad spec or checkpoint fails before any worker starts
        policy = make_policy(cfg.policy, **_policy_kwargs(cfg.target_return))
    except (PolicySpecError, FileNotFoundError, ValueError) as err:
        raise CliError(str(err)) from None
    check_disjoint(seeds, training_seeds(policy), f"the training data of {cfg.policy}")
    check_disjoint(seeds, cfg.exclude_seeds, "the excluded (dataset) seeds")
    jobs = [(s, str(cfg.video_dir / f"episode_{k:03d}_seed{s}.mp4")
             if cfg.video_dir and k < cfg.video_episodes else None) for k, s in enumerate(seeds)]
    results = []
    bar = tqdm(total=len(jobs), desc=f"eval {cfg.policy}", unit="ep", dynamic_ncols=True)
    if cfg.workers == 1:
        import torch

        # batch-1 inference each step: extra threads only add synchronisation (measured ~7x slower
        # with two busy processes of 2 threads on 2 cores)
        torch.set_num_threads(1)
        _Worker.env = make_env(fast=cfg.fast_env, max_episode_steps=cfg.max_steps)
        _Worker.policy = policy
        it = map(_eval_one, jobs)
        pool = None
    else:
        # an executor raises BrokenProcessPool if a worker dies, where mp.Pool would wait forever
        pool = ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                   initargs=(cfg.policy, cfg.target_return, cfg.fast_env, cfg.max_steps))
        it = pool.map(_eval_one, jobs)
    try:
        for res in it:
            results.append(res)
            bar.update(1)
            bar.set_postfix_str(f"mean return {np.mean([r['return'] for r in results]):.1f}")
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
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
        "max_steps": cfg.max_steps,
    }
    if getattr(getattr(policy, "config", None), "model_type", None) == "dt":  # the return it was conditioned on
        out["target_return"] = float(policy.target_return)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help="random, pursuit:skill=S, ppo:PATH, ppo-lstm:PATH, "
                                                       "or a dt/bc checkpoint folder or Hub id")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="draws the evaluation env seeds")
    parser.add_argument("--target-return", type=float, default=None,
                        help="DT conditioning (default: from the best returns of its training data)")
    parser.add_argument("--workers", type=int, default=1, help="episodes in parallel processes")
    parser.add_argument("--max-steps", type=int, default=None, help="cut episodes at T steps")
    parser.add_argument("--out", type=Path, default=None, help="results JSON (a return histogram PNG beside it)")
    parser.add_argument("--video", type=Path, default=None, help="folder for rollout videos")
    parser.add_argument("--video-episodes", type=int, default=3, help="how many rollouts --video saves")
    parser.add_argument("--stock-env", action="store_true", help="gymnasium's CarRacing-v3, not ldt's fast one")


def run(args) -> int:
    cfg = EvalConfig(policy=args.policy, episodes=args.episodes, seed=args.seed,
                     target_return=args.target_return, workers=args.workers, fast_env=not args.stock_env,
                     max_steps=args.max_steps, video_dir=args.video, video_episodes=args.video_episodes)
    if args.max_steps is not None and args.max_steps <= 0:
        raise CliError(f"--max-steps must be positive, got {args.max_steps}")
    res = evaluate(cfg)
    print(f"{res['policy']}: {res['mean']:.1f} ± {res['std']:.1f} over {res['episodes']} episodes")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
        plot_returns(args.out.with_suffix(".png"), res["returns"], f"{res['policy']} ({res['episodes']} episodes)")
    return 0
