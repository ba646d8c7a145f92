"""`ldt eval`: any policy in CarRacing over seeds disjoint from its training data: mean ± std return.

The verb: its flags, the --out file and the card's model-index. The loop itself is ldt/evaluation/loop.py
(`evaluate`), the lockstep stepping ldt/env/lockstep.py, the datatrove shards ldt/evaluation/shards.py.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ldt.core.argtypes import positive_int, nonneg_int, finite_float
from ldt.core.atomic import atomic_write_text
from ldt.cards.checkpoints import record_eval_in_checkpoint
from ldt.engine import add_engine_arguments, engine_options
from ldt.env.factory import add_renderer_argument, renderer_from_args
from ldt.core.errors import OutputFolderError, UsageError
from ldt.evaluation.loop import DEFAULT_ENVS_PER_WORKER, DEFAULT_EVAL_SEED, EvalConfig, evaluate, plot_returns
from ldt.core.devices import add_device_argument
from ldt.core.precision import add_precision_argument
from ldt.core.runs import claim_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help="random, pursuit:skill=S, ppo:PATH, ppo-lstm:PATH, "
                                                       "or a dt/bc checkpoint folder or Hub id")
    parser.add_argument("--episodes", type=positive_int, default=10, help="evaluation episodes, one env seed each")
    parser.add_argument("--seed", type=nonneg_int, default=DEFAULT_EVAL_SEED, help="draws the evaluation env seeds")
    parser.add_argument("--target-return", type=finite_float, default=None,
                        help="DT conditioning (default: from the best returns of its training data)")
    parser.add_argument("--encoder", default=None, metavar="ID_OR_DIR",
                        help="a latent policy's encoder (folder or Hub id) instead of the one its config.json "
                             "records; refused unless its content hash is the recorded one")
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--envs-per-worker", type=positive_int, default=DEFAULT_ENVS_PER_WORKER,
                        help="environments each worker steps in lockstep, batching the encoder and the policy "
                             f"across them; 1 = one episode at a time (default: {DEFAULT_ENVS_PER_WORKER})")
    add_precision_argument(parser)
    add_device_argument(parser)  # a checkpoint policy's models (scripted drivers have none)
    add_engine_arguments(parser)
    parser.add_argument("--max-steps", type=positive_int, default=None, help="cut episodes at T steps")
    parser.add_argument("--out", type=Path, default=None, help="results JSON (a return histogram PNG beside it)")
    parser.add_argument("--video", type=Path, default=None, help="folder for rollout videos")
    parser.add_argument("--video-episodes", type=nonneg_int, default=3, help="how many rollouts --video saves")
    add_renderer_argument(parser)  # recorded in eval.json
    parser.add_argument("--force", action="store_true",
                        help="overwrite an --out file that `ldt eval` did not write")
    parser.add_argument("--world-model", default=None, metavar="ID_OR_DIR",
                        help="drive a latent policy in this world model's dream (`ldt train-world-model`) instead of "
                             "CarRacing: no renderer, no encoder; dreams start from its held-out episodes")
    parser.add_argument("--update-card", action="store_true",
                        help="record this evaluation in the checkpoint's model card (its model-index and headline); "
                             "without it the checkpoint folder is left as it is")


def _dream(args) -> int:
    import json

    from ldt.evaluation.dream import dream_evaluate

    res = dream_evaluate(args.policy, args.world_model, episodes=args.episodes, seed=args.seed,
                         max_steps=args.max_steps or 1000, target_return=args.target_return)
    ends = {k: res["ended_by"].count(k) for k in sorted(set(res["ended_by"]))}
    print(f"{res['policy']} in the dream of {args.world_model}: {res['mean']:.1f} ± {res['std']:.1f} over "
          f"{res['episodes']} dreams (ended by {ends}); weighted by the model's termination probability "
          f"{res['expected_mean']:.1f}, {1 - sum(res['survival']) / len(res['survival']):.2f} of them expected "
          "terminated" + (f" -> {args.out}" if args.out else ""))
    if args.out:
        args.out.write_text(json.dumps({"ldt_kind": "eval", "dream": True, **res}, indent=2) + "\n")
    return 0


def run(args) -> int:
    if args.world_model:
        if args.out:
            claim_file(args.out, "eval", args.force)
        return _dream(args)
    cfg = EvalConfig(policy=args.policy, episodes=args.episodes, seed=args.seed,
                     target_return=args.target_return, workers=args.workers,
                     envs_per_worker=args.envs_per_worker, precision=args.precision, encoder=args.encoder, device=args.device,
                     renderer=renderer_from_args(args), max_steps=args.max_steps, video_dir=args.video,
                     video_episodes=args.video_episodes, engine=engine_options(args), out=args.out)
    if args.max_steps is not None and args.max_steps <= 0:
        raise UsageError(f"--max-steps must be positive, got {args.max_steps}")
    if args.out:  # refused before any episode runs: a folder, or a file eval did not write (ldt.core.runs)
        claim_file(args.out, "eval", args.force)
        png = args.out.with_suffix(".png")
        if png.exists() and not args.out.exists() and not args.force:
            raise OutputFolderError(f"--out {args.out}: would overwrite {png}, which `ldt eval` did not write "
                                    "(pass --force to overwrite)")
    res = evaluate(cfg)
    if res.get("submitted"):
        return 0
    print(f"{res['policy']}: {res['mean']:.1f} ± {res['std']:.1f} over {res['episodes']} episodes")
    if args.update_card:  # asked for: a debug run (1 episode, 30 steps) must not become the card's headline
        card = record_eval_in_checkpoint(cfg.policy, res)
        print(f"wrote {card / 'README.md'}" if card else f"--update-card: {cfg.policy} is not a local checkpoint folder; no card")
    if args.out:
        atomic_write_text(args.out, json.dumps({**res, "ldt_kind": "eval"}, indent=2) + "\n")
        plot_returns(args.out.with_suffix(".png"), res["returns"], f"{res['policy']} ({res['episodes']} episodes)")
        print(f"wrote {args.out} and {args.out.with_suffix('.png')}")
    return 0
