"""`ldt select-target`: choose a return-conditioned checkpoint's target return on validation seeds.

    ldt select-target --policy DIR --candidates 600,800,1000 [--episodes 20] [--seed S] [--max-steps T]

The search is ldt.evaluation.target_search's (`select_target`); this module is the command.
"""

from __future__ import annotations

from pathlib import Path

from ldt.env.factory import add_validation_arguments, renderer_from_args
from ldt.evaluation.target_search import parse_candidates, select_target


def add_arguments(parser) -> None:
    parser.add_argument("--policy", required=True, type=Path, metavar="DIR", help="a local dt checkpoint folder")
    parser.add_argument("--candidates", required=True, metavar="R1,R2,...", help="target returns to try")
    add_validation_arguments(parser, "candidate")  # the renderer is recorded in config.json's target_search


def run(args) -> int:
    select_target(args.policy, parse_candidates(args.candidates), episodes=args.episodes, seed=args.seed,
                  max_steps=args.max_steps, workers=args.workers, renderer=renderer_from_args(args), device=args.device)
    return 0


__all__ = ["add_arguments", "run"]
