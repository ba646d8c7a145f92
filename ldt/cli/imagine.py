"""`ldt imagine`: latent policies driven in a world model's dream from real prefixes, the continuations that beat
what really happened (pessimistically) written as a latent dataset of imagined segments, every frame tagged.

    ldt imagine --world-model mine/wm --policy mine/dt --policy mine/bc --segments 256 --out mine/imagined
    ldt train dt --dataset mine/latent --imagined mine/imagined --imagined-fraction 0.25 --out mine/dt-dream

The dreams start in the world model's training episodes (its held-out ones stay for judging it); see
ldt.evaluation.imagine for the filter, ldt.data.imagined for the dataset.
"""

from __future__ import annotations

import argparse

from ldt.core.argtypes import nonneg_float, nonneg_int, positive_float, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world-model", required=True, metavar="ID_OR_DIR", help="`ldt train-world-model` checkpoint")
    parser.add_argument("--policy", action="append", required=True, metavar="ID_OR_DIR",
                        help="repeatable: a latent policy (dt, bc, a peer) that drives dreams; they share --segments")
    parser.add_argument("--out", required=True, metavar="DIR", help="the imagined latent dataset to write")
    parser.add_argument("--segments", type=positive_int, default=64, help="dreams to roll out, all policies together")
    parser.add_argument("--horizon", type=positive_int, default=100, help="dreamt steps at most per segment")
    parser.add_argument("--pessimism", type=nonneg_float, default=1.0,
                        help="kept if predicted return − this × summed uncertainty × reward spread beats the real "
                             "return over the same steps")
    parser.add_argument("--keep-all", action="store_true", help="keep every continuation (the filter's ablation)")
    parser.add_argument("--no-uncertainty-stop", action="store_true",
                        help="dream on where the ensemble disagrees (the uncertainty stop's ablation)")
    parser.add_argument("--target-return", type=float, default=None, help="a DT's target return (default its own)")
    parser.add_argument("--noise", type=nonneg_float, default=0.0, help="Gaussian noise on the actions (std)")
    parser.add_argument("--top-percent", type=positive_float, default=None,
                        help="start dreams only in the best X%% of the training episodes by return (as train's "
                             "--top-percent filters real data)")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="draws the starts and the noise")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")


def run(args) -> int:
    import torch

    from ldt.evaluation.imagine import imagine  # torch: not for --help

    if args.threads:
        torch.set_num_threads(args.threads)
    res = imagine(args.world_model, args.policy, args.out, segments=args.segments, horizon=args.horizon,
                  seed=args.seed, keep_all=args.keep_all, uncertainty_stop=not args.no_uncertainty_stop,
                  pessimism=args.pessimism, target_return=args.target_return, noise=args.noise,
                  top_percent=args.top_percent)
    gain = "–" if res["mean_gain"] is None else f"{res['mean_gain']:+.1f}"
    print(f"ldt imagine: kept {res['kept']} of {res['tried']} dreams (mean pessimistic gain over the real "
          f"continuation {gain}); {res['episodes']} episodes, {res['imagined_frames']} of {res['frames']} frames "
          f"imagined, {res['cpu_seconds']} CPU-s -> {args.out}")
    return 0


__all__ = ["add_arguments", "run"]
