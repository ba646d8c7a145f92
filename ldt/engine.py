"""The execution engine of sharded verbs: datatrove's Local/Ray/Slurm executors behind `--executor`.

A sharded verb (collect, encode, eval) splits its plan into `--tasks` contiguous shards. Each shard is a
datatrove task: `ShardStep.run(data, rank, world_size)` calls the verb's picklable job, which writes one
finished result per shard under the verb's shards folder (`OUT.shards/`), so a rerun after a kill keeps the
finished shards (datatrove's completion markers, and the shard's own output) and reruns the rest. The verb
then merges the shards in rank order. A shard that fails on bad input (an `LdtError`) leaves its one-line
message in `errors/shard-RRRRR.txt`; the command then fails with it, naming the shard, whichever executor
ran it (Ray's executor only logs a task's exception).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from datatrove.pipeline.base import PipelineStep

from ldt.core.argtypes import positive_int, nonneg_int, positive_float
from ldt.core.errors import LdtError, UsageError
from ldt.core.leader_bound import bind_task, preload_in_forkserver

EXECUTORS = ("local", "ray", "slurm")


class ShardError(LdtError):
    """A shard failed on bad input (its message names the shard), or did not complete."""


@dataclass
class EngineOptions:
    executor: str = "local"
    tasks: int | None = None      # None: the verb's own in-process path (local only)
    workers: int = 1              # tasks running at once
    cpus_per_task: int = 1
    gpus_per_task: int = 0
    gpus_per_train_task: int = 0  # benchmark: GPUs of a DT-family training cell's task (ldt.benchmark.cells)
    mem_per_cpu_gb: float = 2.0
    partition: str | None = None  # slurm
    time: str | None = None       # slurm time limit, e.g. 01:00:00
    logging_dir: Path | None = None
    ray_address: str | None = None  # None: as ray.init() (RAY_ADDRESS, this machine's cluster, else a new one)

    @property
    def sharded(self) -> bool:
        return self.executor != "local" or self.tasks is not None


def add_engine_arguments(parser: argparse.ArgumentParser, workers: bool = False, tasks: bool = True,
                         logging_default: str = "OUT.shards/logs"):
    """`--executor`, `--tasks` and the engine's options; `workers` adds `--workers` (a verb without one),
    `tasks=False` leaves `--tasks` out (benchmark: its cells are the tasks)."""
    g = parser.add_argument_group("execution engine (datatrove)")
    g.add_argument("--executor", choices=EXECUTORS, default="local",
                   help="local (default), ray (a cluster, or a local instance it starts: pip install 'ldt[ray]') "
                        "or slurm (sbatch)")
    if tasks:
        g.add_argument("--tasks", type=positive_int, default=None,
                       help="shards, each a datatrove task (default: one process pool in this process with "
                            "--executor local, --workers tasks otherwise)")
    if workers:
        g.add_argument("--workers", type=positive_int, default=1, help="tasks running at once")
    g.add_argument("--cpus-per-task", type=positive_int, default=1, help="CPUs reserved per task (ray, slurm)")
    g.add_argument("--gpus-per-task", type=nonneg_int, default=0, help="GPUs reserved per task (ray, slurm)")
    g.add_argument("--mem-per-cpu-gb", type=positive_float, default=2.0, help="memory reserved per CPU (ray, slurm)")
    g.add_argument("--partition", default=None, help="slurm partition (required with --executor slurm)")
    g.add_argument("--time", dest="slurm_time", default=None, help="slurm time limit per task, e.g. 02:00:00")
    g.add_argument("--logging-dir", type=Path, default=None,
                   help=f"datatrove's logs, stats and completion markers (default: {logging_default})")
    g.add_argument("--ray-address", default=None,
                   help="the Ray cluster to join (default: as ray.init(): RAY_ADDRESS, else the cluster `ray start` "
                        "made on this machine, else a new local instance)")
    return g  # the group, for a verb's own engine options


def engine_options(args: argparse.Namespace) -> EngineOptions:
    opts = EngineOptions(executor=args.executor, tasks=args.tasks, workers=args.workers,
                         cpus_per_task=args.cpus_per_task, gpus_per_task=args.gpus_per_task,
                         mem_per_cpu_gb=args.mem_per_cpu_gb, partition=args.partition, time=args.slurm_time,
                         logging_dir=args.logging_dir, ray_address=args.ray_address)
    if opts.gpus_per_task < 0:
        raise UsageError(f"--gpus-per-task must be 0 or more, got {opts.gpus_per_task}")
    if opts.mem_per_cpu_gb <= 0:
        raise UsageError(f"--mem-per-cpu-gb must be positive, got {opts.mem_per_cpu_gb}")
    if opts.executor == "slurm" and not opts.partition:
        raise UsageError("--executor slurm needs --partition")
    check_available(opts.executor)
    return opts


def check_available(executor: str) -> None:
    """Refuse an optional engine that is not installed here, before anything runs."""
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError("--executor ray needs Ray: pip install 'ldt[ray]'") from None
    if executor == "slurm" and shutil.which("sbatch") is None:
        raise UsageError("--executor slurm needs Slurm's sbatch on PATH (run it on the cluster's login node)")


def shard_range(n: int, world_size: int, rank: int) -> tuple[int, int]:
    """Items [lo, hi) of shard `rank`: contiguous, so shards merged in rank order keep the plan's order."""
    return rank * n // world_size, (rank + 1) * n // world_size


def task_count(opts: EngineOptions, n_items: int, what: str) -> int:
    tasks = opts.tasks if opts.tasks is not None else opts.workers
    if tasks > n_items:
        raise UsageError(f"--tasks {tasks} is more than the {n_items} {what} to shard")
    return tasks


def pin_plan(shards: Path, plan: dict, logging_dir: Path) -> None:
    """Record the plan the shards belong to; a rerun must bring the same plan (finished shards are reused)."""
    path = shards / "plan.json"
    plan = json.loads(json.dumps(plan))  # compared as JSON reads it back (tuples are lists)
    if path.exists():
        old = json.loads(path.read_text())
        if old != plan:
            diff = sorted(k for k in set(old) | set(plan) if old.get(k) != plan.get(k))
            raise UsageError(f"{shards} holds shards of another plan ({', '.join(diff)} differ); rerun the same "
                             "command to finish it, or remove that folder to start over")
        return
    shards.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(logging_dir / "completions", ignore_errors=True)  # markers of an earlier, merged plan
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(plan, indent=2, sort_keys=True))
    tmp.rename(path)


class ShardStep(PipelineStep):
    """The datatrove pipeline step of one sharded job: `job(rank, world_size)` writes the shard's result."""

    name = "ldt shard"
    type = "ldt"

    def __init__(self, job, errors: str, leader: int | None = None):
        super().__init__()
        self.job, self.errors, self.leader = job, errors, leader  # leader: the local executor's pid

    def run(self, data=None, rank: int = 0, world_size: int = 1):
        err_file = Path(self.errors) / f"shard-{rank:05d}.txt"
        err_file.unlink(missing_ok=True)
        if self.leader is not None:
            bind_task(self.leader)  # a killed leader's rerun owns the shard now
        _log_where(rank)
        try:
            with self.track_time(unit="shard"):  # datatrove's stats then show each shard's real runtime
                self.job(rank, world_size)
        except LdtError as err:
            msg = f"shard {rank} of {world_size} ({self.job.describe(rank, world_size)}): {err}"
            err_file.parent.mkdir(parents=True, exist_ok=True)
            err_file.write_text(msg + "\n")
            raise ShardError(msg) from None
        return None


def _log_where(rank: int) -> None:
    """Name the machine (and the Ray node) that runs a shard in its task log under --logging-dir."""
    import socket

    from datatrove.utils.logging import logger

    where = f"host {socket.gethostname()} pid {os.getpid()}"
    if os.environ.get("DATATROVE_EXECUTOR") == "RAY":
        import ray

        where += f" ray node {ray.get_runtime_context().get_node_id()}"
    logger.info(f"ldt shard {rank} runs on {where}")


def make_executor(opts: EngineOptions, pipeline: list, tasks: int, logging_dir: Path, job_name: str,
                  depends=None, skip_completed: bool = True, run_on_dependency_fail: bool = False):
    """The datatrove executor for `opts`; a missing optional engine is a one-line error.

    `skip_completed=False`: run every rank whatever datatrove's markers say (the caller keeps its own record);
    `run_on_dependency_fail`: Slurm starts the job once `depends` ended, failed or not (`afterany`).
    """
    logging_dir = str(logging_dir)
    workers = min(opts.workers, tasks)
    if opts.executor == "local":
        from datatrove.executor import LocalPipelineExecutor

        preload_in_forkserver()
        # spawn-like start: no forked torch / pygame state in the tasks
        return LocalPipelineExecutor(pipeline, tasks=tasks, workers=workers, logging_dir=logging_dir,
                                     depends=depends, start_method="forkserver", skip_completed=skip_completed)
    if opts.executor == "ray":
        import ray
        from datatrove.executor import RayPipelineExecutor

        if not ray.is_initialized():
            try:
                ray.init(address=opts.ray_address, log_to_driver=False, logging_level="ERROR")
            except ConnectionError as err:
                raise UsageError(f"--executor ray: no Ray cluster at {opts.ray_address!r} ({err}); start one with "
                                 "`ray start --head`, or leave --ray-address out for a local instance") from None
        return RayPipelineExecutor(pipeline, tasks=tasks, workers=workers, logging_dir=logging_dir,
                                   depends=depends, skip_completed=skip_completed, cpus_per_task=opts.cpus_per_task,
                                   gpus_per_task=opts.gpus_per_task, mem_per_cpu_gb=opts.mem_per_cpu_gb)
    import sys

    from datatrove.executor import SlurmPipelineExecutor

    activate = Path(sys.prefix) / "bin" / "activate"  # the tasks run in this environment (a shared filesystem)
    return SlurmPipelineExecutor(pipeline, tasks=tasks, workers=workers, logging_dir=logging_dir,
                                 venv_path=str(activate) if activate.exists() else None,
                                 depends=depends, skip_completed=skip_completed, job_name=job_name,
                                 run_on_dependency_fail=run_on_dependency_fail, partition=opts.partition,
                                 time=opts.time or "24:00:00", cpus_per_task=opts.cpus_per_task,
                                 mem_per_cpu_gb=opts.mem_per_cpu_gb,
                                 sbatch_args={"gres": f"gpu:{opts.gpus_per_task}"} if opts.gpus_per_task else None)


def shard_pipeline(job, errors: Path, local: bool = False) -> list:
    return [ShardStep(job, str(errors), os.getpid() if local else None)]


def run_shards(opts: EngineOptions, job, tasks: int, shards: Path, logging_dir: Path, job_name: str,
               merge_job=None) -> bool:
    """Run every unfinished shard of `job`; True when all are done here (False: submitted to Slurm).

    With Slurm the merge cannot wait in this process: `merge_job` runs as a one-task job that depends on the
    shards' job array.
    """
    errors = shards / "errors"
    executor = make_executor(opts, shard_pipeline(job, errors, opts.executor == "local"), tasks, logging_dir, job_name)
    if opts.executor == "slurm" and not executor.get_incomplete_ranks(skip_completed=True):
        return True  # a rerun once the array is done: merge here
    if opts.executor == "slurm" and merge_job is None:
        executor.run()
        print(f"submitted {tasks} tasks to Slurm (logs: {logging_dir}); rerun the same command once they are "
              "done to merge them")
        return False
    if opts.executor == "slurm":
        merge = make_executor(opts, shard_pipeline(merge_job, errors), 1, logging_dir.with_name("merge-logs"),
                              job_name + "-merge", depends=executor)
        merge.run()
        print(f"submitted {tasks} tasks and their merge to Slurm (logs: {logging_dir})")
        return False
    try:
        executor.run()
    except ShardError:
        raise
    except Exception:
        _raise_shard_errors(errors)
        raise  # not bad input: a bug, with its traceback
    incomplete = executor.get_incomplete_ranks(skip_completed=True)
    if incomplete:
        _raise_shard_errors(errors)
        raise ShardError(f"shard(s) {incomplete} did not complete; see {logging_dir}/logs, then rerun the same "
                         "command (finished shards are kept)")
    return True


def _raise_shard_errors(errors: Path) -> None:
    found = sorted(errors.glob("shard-*.txt")) if errors.is_dir() else []
    if found:
        raise ShardError(found[0].read_text().strip())
