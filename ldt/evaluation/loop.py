"""The evaluation loop: a policy's episodes on fresh seeds, in this process, worker processes or datatrove
tasks, summarised as mean ± std return. `ldt eval`, `ldt select-target`, `ldt reproduce`, the benchmark and
PPO's final evaluation all call `evaluate(EvalConfig(...))`.

Each worker process steps `envs_per_worker` environments in lockstep (ldt/env/lockstep.py): one encoder call and
one model call per step serve all of them. Episodes are independent, so a deterministic policy gives the
same return per seed whatever the batch size, the number of workers or of tasks.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ldt.engine import EngineOptions
from ldt.env.factory import DEFAULT_RENDERER, Renderer, draw_seeds, make_env
from ldt.core.errors import LdtError, UsageError
from ldt.core import leader_bound
from ldt.evaluation.shards import EvalShard, eval_sharded, shards_folder
from ldt.env.lockstep import lockstep_capacity, run_lockstep
from ldt.policies import PolicySpecError, make_policy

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
    precision: str = "auto"       # encoder + model inference: auto | fp32 | bf16 (ldt.core.precision)
    device: str | None = None     # the torch device of a checkpoint policy's models (None: cpu)
    encoder: str | None = None    # a latent policy's encoder, instead of the one its config records (hash-checked)
    renderer: Renderer = DEFAULT_RENDERER  # what draws the frames (ldt.env.factory.Renderer)
    max_steps: int | None = None
    video_dir: Path | None = None
    video_episodes: int = 3  # rollouts saved under --video (the first ones)
    exclude_seeds: set[int] = field(default_factory=set)  # e.g. a dataset's seeds (reproduce)
    validation: bool = False  # a target search (ldt.cli.select_target): its own validation seeds are allowed
    engine: EngineOptions | None = None  # --executor/--tasks: seed shards as datatrove tasks (ldt.evaluation.shards)
    out: Path | None = None  # eval.json: its shards are kept beside it across a kill


def policy_kwargs(target_return: float | None, encoder: str | None = None, precision: str = "auto",
                  device: str | None = None) -> dict:
    kwargs = {} if target_return is None else {"target_return": target_return}
    if device is not None:
        kwargs["device"] = device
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
        raise UsageError(f"{len(overlap)} evaluation seed(s) are in {what} (e.g. {overlap[:3]}); "
                       "choose another --seed")


class _Worker:
    envs: list = []
    policy = None


def _worker_init(spec: str, kwargs: dict, renderer: Renderer, max_steps: int | None, n_envs: int) -> None:
    import torch

    # batched inference is still small matrices: extra threads per worker only add synchronisation
    torch.set_num_threads(1)
    _Worker.policy = make_policy(spec, **kwargs)
    _Worker.envs = [make_env(renderer, max_episode_steps=max_steps) for _ in range(n_envs)]


def _eval_chunk(jobs: list[tuple[int, str | None]]) -> list[dict]:
    return run_lockstep(_Worker.envs, _Worker.policy, jobs)


def _chunks(jobs: list, workers: int, per_worker: int) -> list[list]:
    """Jobs split into equal chunks of at most `per_worker`, a multiple of `workers` of them where possible."""
    rounds = math.ceil(len(jobs) / (workers * per_worker))
    size = max(1, math.ceil(len(jobs) / (workers * rounds)))
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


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
    try:  # load once here: a bad spec or checkpoint fails before any worker starts
        policy = make_policy(cfg.policy, **policy_kwargs(cfg.target_return, cfg.encoder, cfg.precision, cfg.device))
    except LdtError:
        raise
    except (PolicySpecError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    if cfg.encoder is not None and not hasattr(policy, "encoder"):
        raise UsageError(f"--encoder applies to latent policy checkpoints; {cfg.policy!r} is not one")
    return policy


def _check_counts(cfg: EvalConfig) -> None:
    for flag, value in (("--episodes", cfg.episodes), ("--workers", cfg.workers),
                        ("--envs-per-worker", cfg.envs_per_worker)):
        if value <= 0:
            raise UsageError(f"{flag} must be positive, got {value}")


def _jobs(cfg: EvalConfig, policy) -> list[tuple[int, str | None]]:
    """(seed, video path or None) per episode, after refusing seeds the policy was trained or tuned on."""
    seeds = draw_seeds(cfg.seed, cfg.episodes)
    check_disjoint(seeds, training_seeds(policy), f"the training data of {cfg.policy}")
    if not cfg.validation:
        check_disjoint(seeds, training_seeds(policy, "val_seeds"),
                       f"the validation seeds {cfg.policy}'s target return was chosen on")
    check_disjoint(seeds, cfg.exclude_seeds, "the excluded (dataset) seeds")
    return [(s, str(cfg.video_dir / f"episode_{k:03d}_seed{s}.mp4")
             if cfg.video_dir and k < cfg.video_episodes else None) for k, s in enumerate(seeds)]


def evaluate(cfg: EvalConfig) -> dict:
    """Run the episodes (in worker processes when cfg.workers > 1) and return the results dict."""
    from ldt.core.progress import progress_bar  # lazy: a library caller that never evaluates does not import tqdm

    _check_counts(cfg)
    policy = load_eval_policy(cfg)
    jobs = _jobs(cfg, policy)
    per_worker = min(cfg.envs_per_worker, lockstep_capacity(policy) or cfg.envs_per_worker)
    workers = min(cfg.workers, len(jobs))
    results: list[dict] = []
    bar = progress_bar(total=len(jobs), desc=f"eval {cfg.policy}", unit="ep", dynamic_ncols=True)

    def done(chunk: list[dict]) -> None:
        results.extend(chunk)
        bar.update(len(chunk))
        bar.set_postfix_str(f"mean return {np.mean([r['return'] for r in results]):.1f}")

    t0 = time.perf_counter()
    try:
        n_envs = _run_jobs(cfg, policy, jobs, workers, per_worker, done)
    finally:
        bar.close()
    if n_envs is None:
        return {"submitted": True}  # to Slurm: the same command, rerun, merges
    return _summary(cfg, policy, jobs, results, workers, n_envs, time.perf_counter() - t0)


def _run_jobs(cfg: EvalConfig, policy, jobs: list, workers: int, per_worker: int, done) -> int | None:
    """Every job's result through `done(chunk)`; returns the envs per worker (None: submitted to Slurm)."""
    if cfg.engine is not None and cfg.engine.sharded:
        sharded = _eval_sharded(cfg, jobs, per_worker)
        if sharded is None:
            return None
        done(sharded)
        return min(per_worker, len(jobs))
    if workers == 1:
        import torch

        # small-matrix inference each step: extra threads only add synchronisation (measured ~7x slower
        # with two busy processes of 2 threads on 2 cores)
        torch.set_num_threads(1)
        n_envs = min(per_worker, len(jobs))
        envs = [make_env(cfg.renderer, max_episode_steps=cfg.max_steps) for _ in range(n_envs)]
        run_lockstep(envs, policy, jobs, on_result=lambda r: done([r]))
        for env in envs:
            env.close()
        return n_envs
    chunks = _chunks(jobs, workers, per_worker)
    n_envs = max(len(c) for c in chunks)
    # an executor raises BrokenProcessPool if a worker dies, where mp.Pool would wait forever
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                               initializer=leader_bound.initializer(_worker_init),
                               initargs=(cfg.policy, policy_kwargs(cfg.target_return, cfg.encoder, cfg.precision, cfg.device),
                                         cfg.renderer, cfg.max_steps, n_envs))
    try:
        for chunk in pool.map(_eval_chunk, chunks):
            done(chunk)
    finally:
        pool.shutdown(cancel_futures=True)
    return n_envs


def _summary(cfg: EvalConfig, policy, jobs: list, results: list[dict], workers: int, n_envs: int,
             wall: float) -> dict:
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
        "env_id": Renderer.parse(cfg.renderer).env_id,
        "renderer": str(Renderer.parse(cfg.renderer)),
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
    shards, temporary = shards_folder(cfg.out)
    kwargs = policy_kwargs(cfg.target_return, cfg.encoder, cfg.precision, cfg.device)
    shard = EvalShard(cfg.policy, kwargs, cfg.renderer, cfg.max_steps, per_worker, jobs, str(shards))
    plan = {"policy": cfg.policy, "kwargs": kwargs, "jobs": jobs, "renderer": str(cfg.renderer),
            "max_steps": cfg.max_steps, "per_task_envs": per_worker}
    try:
        return eval_sharded(cfg.engine, shard, plan)
    finally:
        if temporary:
            shutil.rmtree(shards, ignore_errors=True)


__all__ = ["DEFAULT_EVAL_SEED", "DEFAULT_ENVS_PER_WORKER", "EvalConfig", "evaluate", "load_eval_policy",
           "policy_kwargs", "training_seeds", "check_disjoint", "plot_returns"]
