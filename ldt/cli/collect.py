"""`ldt collect`: roll out a mixture of behaviour policies into a raw LeRobotDataset v3.0.

Crash safety. lerobot cannot read a dataset before `finalize()`, so nothing is ever appended to the
published dataset in place. Each episode is written as its own small finalized dataset under
`OUT.parts/ep-NNNNNN` (ldt/collect/recording.py; to a temporary name first, then renamed: it exists whole or not
at all). Every few episodes the published `OUT` and the finished parts are merged into a new folder that
then replaces `OUT` by rename (ldt/collect/parts.py). A `kill -9` at any point leaves `OUT` as the last
merged dataset (whole episodes only) and the newer episodes in `OUT.parts`; `--resume` merges those and
collects the rest. Episode i always gets seed `seeds[i]` and policy `i % P`, so a resumed run draws exactly
the episodes an uninterrupted one would.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ldt.core.argtypes import nonneg_int, positive_int
from ldt.collect.parts import is_dataset, recover_swap
from ldt.engine import add_engine_arguments, engine_options
from ldt.env.factory import add_renderer_argument, draw_seeds
from ldt.core.errors import UsageError
from ldt.policies import PolicySpecError, make_policy, validate_spec
from ldt.core.runs import claim
from ldt.cli.renamed import add_renamed_append
from ldt.collect.collection import (collect_in_process, collect_in_shards, collected_by_ldt, plan_meta,
                                   resumed_plan)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # --behaviour: the policies that make the data (as in `reproduce`); `--policy` is the one `eval` evaluates
    add_renamed_append(parser, "--behaviour", "--policy", default=[], metavar="SPEC",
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
    add_engine_arguments(parser)  # --executor/--tasks: episode shards as datatrove tasks (ldt.collect.shards)


def _check_args(args) -> None:
    if args.episodes <= 0:
        raise UsageError(f"--episodes must be positive, got {args.episodes}")
    if args.workers <= 0:
        raise UsageError(f"--workers must be positive, got {args.workers}")
    if args.max_steps is not None and args.max_steps <= 0:
        raise UsageError(f"--max-steps must be positive, got {args.max_steps}")
    if args.publish_every <= 0:
        raise UsageError(f"--publish-every must be positive, got {args.publish_every}")
    for spec in args.behaviour:
        try:
            validate_spec(spec)
        except PolicySpecError as err:
            raise UsageError(str(err)) from None
    if args.episodes < len(args.behaviour):  # episode i goes to policy i mod P: the last ones would get none
        idle = ", ".join(args.behaviour[args.episodes:])
        print(f"note: --episodes {args.episodes} with {len(args.behaviour)} policies: {idle} get no episode "
              f"(give --episodes {len(args.behaviour)} or more for one each)", file=sys.stderr)


def run(args) -> int:
    _check_args(args)
    opts = engine_options(args)
    out: Path = args.out.resolve()
    parts = out.with_name(out.name + ".parts")
    recover_swap(out)
    if not args.resume and any(parts.glob("ep-*")):
        raise UsageError(f"{parts} holds finished episodes of an interrupted collection; pass --resume to "
                       "complete it (or choose another --out)")
    # --out is owned (ldt.core.runs): a folder collect did not make is refused before anything is touched
    claim(out, "collect", args.resume, resumable=lambda d: is_dataset(d) or (parts / "plan.json").is_file(),
          legacy=collected_by_ldt)
    prior, specs = resumed_plan(args, out, parts)
    if not specs:
        raise UsageError("give at least one --behaviour SPEC")

    try:  # load every policy once here, so a bad checkpoint fails before any episode runs
        described = [make_policy(s).describe() for s in specs]
    except (PolicySpecError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    repo_id = args.repo_id or (prior or {}).get("repo_id") or f"local/{out.name}"
    meta = plan_meta(args, described, repo_id)

    seeds = draw_seeds(args.seed, args.episodes)
    if opts.sharded:
        return collect_in_shards(opts, out, parts, meta, specs, seeds, args, repo_id)
    return collect_in_process(args, out, parts, meta, specs, seeds, repo_id)
