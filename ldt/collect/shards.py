"""`ldt collect --tasks N` / `--executor ray|slurm`: episode-range shards as datatrove tasks, merged into OUT.

Shard r of N rolls out episodes [r*E/N, (r+1)*E/N) of the same plan as the in-process path (episode i: seed
`seeds[i]`, policy `i % P`), each episode written as its own finished dataset (`shard-R.parts/ep-NNNNNN`, kept
across a kill), then merged into the finished shard dataset `OUT.shards/shard-R`. When every shard is done,
lerobot's `aggregate_datasets` merges them in rank order into OUT (ldt.collect.parts.merge_parts), so OUT's episodes,
frames and metadata are the same whatever N is.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from ldt.collect.parts import merge_parts
from ldt.core.atomic import rename_once
from ldt.engine import EngineOptions, pin_plan, run_shards, shard_range, task_count
from ldt.core.errors import DataError
from ldt.env.factory import Renderer
from ldt.collect.recording import collect_one, worker_init

SHARD_GLOB = "shard-[0-9][0-9][0-9][0-9][0-9]"


@dataclass
class CollectShard:
    """The picklable job of one shard: what `ShardStep` calls in the task's process."""

    specs: list[str]
    seeds: list[int]
    max_steps: int | None
    renderer: Renderer
    shards: str

    def describe(self, rank: int, world_size: int) -> str:
        lo, hi = shard_range(len(self.seeds), world_size, rank)
        return f"episodes {lo}-{hi - 1}"

    def __call__(self, rank: int, world_size: int) -> None:
        from lerobot.datasets.aggregate import aggregate_datasets  # lazy: lerobot is slow to import

        shards = Path(self.shards)
        final = shards / f"shard-{rank:05d}"
        if (final / "meta" / "info.json").exists():  # finished before a kill that beat its completion marker
            return
        parts = shards / f"shard-{rank:05d}.parts"
        parts.mkdir(parents=True, exist_ok=True)
        for stale in parts.glob(".tmp-ep-*"):  # an episode a kill cut short
            shutil.rmtree(stale, ignore_errors=True)
        worker_init(self.specs, self.max_steps, self.renderer, str(parts))
        lo, hi = shard_range(len(self.seeds), world_size, rank)
        for i in range(lo, hi):
            if not (parts / f"ep-{i:06d}").is_dir():
                collect_one((i, self.seeds[i], i % len(self.specs)))
        episodes = [parts / f"ep-{i:06d}" for i in range(lo, hi)]
        tmp = shards / f".tmp-shard-{rank:05d}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        aggregate_datasets(repo_ids=[f"ldt/{p.name}" for p in episodes], aggr_repo_id=f"ldt/{final.name}",
                           roots=episodes, aggr_root=tmp)
        rename_once(tmp, final)  # the shard exists whole or not at all
        shutil.rmtree(parts)


@dataclass
class CollectMerge:
    """The merge as a job of its own: a Slurm job that depends on the shards' array runs it."""

    out: str
    shards: str
    meta: dict
    repo_id: str
    tasks: int

    def describe(self, rank: int, world_size: int) -> str:
        return "merge"

    def __call__(self, rank: int = 0, world_size: int = 1) -> None:
        shards = Path(self.shards)
        missing = [r for r in range(self.tasks) if not (shards / f"shard-{r:05d}" / "meta" / "info.json").exists()]
        if missing:
            raise DataError(f"{shards}: shard(s) {missing} are marked complete but their datasets are "
                                 "missing; remove the folder and collect again")
        merge_parts(Path(self.out), shards, self.meta, self.repo_id, pattern=SHARD_GLOB)
        shutil.rmtree(shards, ignore_errors=True)


def collect_sharded(opts: EngineOptions, out: Path, meta: dict, specs: list[str], seeds: list[int],
                    max_steps: int | None, renderer: Renderer, repo_id: str) -> bool:
    """Collect the plan as `--tasks` shards and merge them into `out`; False when submitted to Slurm."""
    tasks = task_count(opts, len(seeds), "episodes")
    shards = out.with_name(out.name + ".shards")
    logging_dir = opts.logging_dir or shards / "logs"
    # the plan pins everything that decides an episode: a rerun reuses finished shards only for the same plan
    pin_plan(shards, {"verb": "collect", "tasks": tasks, "meta": meta, "seeds": seeds}, logging_dir)
    job = CollectShard(specs, seeds, max_steps, renderer, str(shards))
    merge = CollectMerge(str(out), str(shards), meta, repo_id, tasks)
    if not run_shards(opts, job, tasks, shards, logging_dir, f"ldt-collect-{out.name}", merge_job=merge):
        return False
    merge()
    return True
