"""`ldt encode --tasks N` / `--executor ray|slurm`: episode-range shards of one raw dataset as datatrove tasks.

Shard r of N encodes episodes [r*E/N, (r+1)*E/N) (their rows are contiguous in `index`) and saves their
latents as `shard-R.npy` (atomically: whole or absent, so a rerun after a kill keeps it). The encoder runs
one episode at a time either way, so the latents, and the one latent dataset `ldt encode` then writes from
them, are the same whatever N is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ldt.models.encoders import load_encoder
from ldt.engine import EngineOptions, pin_plan, run_shards, shard_range, task_count
from ldt.core.errors import DataError
from ldt.encode.latents import encode_latents


@dataclass
class EncodeShard:
    """The picklable job of one shard: what `ShardStep` calls in the task's process."""

    source: str
    vae: str
    episodes: int
    batch_size: int
    device: str | None
    precision: str  # already resolved (fp32 | bf16): every shard computes alike
    shards: str

    def describe(self, rank: int, world_size: int) -> str:
        lo, hi = shard_range(self.episodes, world_size, rank)
        return f"episodes {lo}-{hi - 1}"

    def __call__(self, rank: int, world_size: int) -> None:
        path = Path(self.shards) / f"shard-{rank:05d}.npy"
        if path.exists():  # finished before a kill that beat its completion marker
            return
        cpus = int(os.environ.get("DATATROVE_CPUS_PER_TASK", "-1"))  # Ray/Slurm: --cpus-per-task; local: -1
        if cpus > 0:
            import torch

            torch.set_num_threads(cpus)  # the task's reservation, not the node's every core
        model, _, _ = load_encoder(self.vae, self.device)
        lo, hi = shard_range(self.episodes, world_size, rank)
        latents = encode_latents(Path(self.source), model, batch_size=self.batch_size, progress=False,
                                 precision=self.precision, episodes=range(lo, hi))
        tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}.npy")
        np.save(tmp, latents)
        tmp.rename(path)


def encode_sharded(opts: EngineOptions, job: EncodeShard, plan: dict, total_frames: int,
                   latent_dim: int) -> np.ndarray | None:
    """The (N, D) latents of every frame by `index`; None when the shards were submitted to Slurm."""
    tasks = task_count(opts, job.episodes, "episodes")
    shards = Path(job.shards)
    logging_dir = opts.logging_dir or shards / "logs"
    pin_plan(shards, {"verb": "encode", "tasks": tasks, **plan}, logging_dir)
    if not run_shards(opts, job, tasks, shards, logging_dir, "ldt-encode", merge_job=None):
        return None
    parts = []
    for r in range(tasks):
        path = shards / f"shard-{r:05d}.npy"
        if not path.exists():
            raise DataError(f"{shards}: shard {r} is marked complete but {path.name} is missing; remove the "
                            "folder and encode again")
        parts.append(np.load(path))
    latents = np.concatenate(parts) if parts else np.empty((0, latent_dim), np.float32)
    if latents.shape != (total_frames, latent_dim):
        raise DataError(f"{shards}: the shards hold {latents.shape[0]} latents for {total_frames} frames; "
                        "remove the folder and encode again")
    return latents
