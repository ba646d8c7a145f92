"""`ldt train dt --select-target R1,R2,...`: after training, choose the DT's evaluation target on validation seeds
(ldt.evaluation.target_search, the same search as `ldt select-target`), so one command trains and chooses."""

from __future__ import annotations

from ldt.core.argtypes import nonneg_int, positive_int
from ldt.core.errors import UsageError
from ldt.env.factory import DEFAULT_VAL_SEED


def add_target_arguments(parser) -> None:
    parser.add_argument("--select-target", metavar="R1,R2,...",
                        help="after training, choose the evaluation target return among these on validation seeds "
                             "(recorded in config.json; `ldt eval` then refuses those seeds)")
    parser.add_argument("--val-episodes", type=positive_int, default=5,
                        help="validation episodes per --select-target candidate")
    parser.add_argument("--val-seed", type=nonneg_int, default=None,
                        help=f"draws the validation env seeds (default {DEFAULT_VAL_SEED}, not eval's default)")
    parser.add_argument("--val-max-steps", type=positive_int, default=None, help="cut validation episodes at T steps")


def target_candidates(args) -> list[float] | None:
    """The parsed --select-target, checked before training starts (a bad list or a model without targets)."""
    from ldt.evaluation.target_search import parse_candidates

    candidates = parse_candidates(args.select_target, "--select-target") if args.select_target else None
    if candidates and args.model != "dt":  # bc ignores returns; reinformer predicts its own conditioning
        raise UsageError(f"--select-target applies to dt only ({args.model} is not conditioned on a target)")
    return candidates


def select_after_training(args, out, candidates: list[float]) -> None:
    from ldt.evaluation.target_search import select_target

    select_target(out, candidates, episodes=args.val_episodes,
                  seed=DEFAULT_VAL_SEED if args.val_seed is None else args.val_seed,
                  max_steps=args.val_max_steps, device=args.device)


__all__ = ["add_target_arguments", "select_after_training", "target_candidates"]
