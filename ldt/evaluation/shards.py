"""`ldt eval --tasks N` / `--executor ray|slurm`: seed shards as datatrove tasks, merged in seed order.

Shard r of N runs jobs [r*E/N, (r+1)*E/N) of the evaluation plan (one env seed each) in lockstep
(ldt.env.lockstep.run_lockstep) and writes its per-episode results to `shard-R.json` (atomically: whole or
absent, so a rerun after a kill keeps it). Episodes are independent, so each seed's return is the same
whatever N is.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ldt.core.atomic import atomic_write_text
from ldt.engine import EngineOptions, pin_plan, run_shards, shard_range, task_count
from ldt.env.factory import Renderer, make_env
from ldt.core.errors import DataError
from ldt.env.lockstep import run_lockstep
from ldt.policies import make_policy


@dataclass
class EvalShard:
    """The picklable job of one shard: what `ShardStep` calls in the task's process."""

    spec: str
    kwargs: dict
    renderer: Renderer
    max_steps: int | None
    per_task_envs: int
    jobs: list  # [(seed, video path or None), ...] in seed order
    shards: str

    def describe(self, rank: int, world_size: int) -> str:
        lo, hi = shard_range(len(self.jobs), world_size, rank)
        return f"seeds {self.jobs[lo][0]}..{self.jobs[hi - 1][0]}"

    def __call__(self, rank: int, world_size: int) -> None:
        import torch

        path = Path(self.shards) / f"shard-{rank:05d}.json"
        if path.exists():  # finished before a kill that beat its completion marker
            return
        torch.set_num_threads(1)  # the tasks share the cores: small-matrix inference gains nothing from more
        lo, hi = shard_range(len(self.jobs), world_size, rank)
        jobs = [tuple(j) for j in self.jobs[lo:hi]]
        policy = make_policy(self.spec, **self.kwargs)
        envs = [make_env(self.renderer, max_episode_steps=self.max_steps)
                for _ in range(min(self.per_task_envs, len(jobs)))]
        results = run_lockstep(envs, policy, jobs)
        for env in envs:
            env.close()
        atomic_write_text(path, json.dumps(results) + "\n")


def shards_folder(out: Path | None) -> tuple[Path, bool]:
    """`OUT.shards` beside --out (kept across a kill), or a temporary folder (removed) when there is no --out."""
    if out is None:
        return Path(tempfile.mkdtemp(prefix="ldt-eval-shards-")), True
    out = Path(out).resolve()
    return out.with_name(out.name + ".shards"), False


def eval_sharded(opts: EngineOptions, shard: EvalShard, plan: dict) -> list[dict] | None:
    """Every episode's result, in seed order; None when the shards were submitted to Slurm."""
    tasks = task_count(opts, len(shard.jobs), "episodes")
    shards = Path(shard.shards)
    logging_dir = opts.logging_dir or shards / "logs"
    pin_plan(shards, {"verb": "eval", "tasks": tasks, **plan}, logging_dir)
    if not run_shards(opts, shard, tasks, shards, logging_dir, "ldt-eval", merge_job=None):
        return None
    results = []
    for r in range(tasks):
        path = shards / f"shard-{r:05d}.json"
        if not path.exists():
            raise DataError(f"{shards}: shard {r} is marked complete but {path.name} is missing; remove the "
                            "folder and evaluate again")
        results.extend(json.loads(path.read_text()))
    shutil.rmtree(shards, ignore_errors=True)
    return results
