"""`ldt select-checkpoint`: score a run's log-spaced snapshots on validation seeds and keep the best one.

    ldt train dt --dataset LATENT --out RUN --steps 8000 --snapshots 4   # RUN/snapshots/step-0001000 ... 0008000
    ldt select-checkpoint --policy RUN --episodes 5                      # RUN/validation.json, RUN/selected/

Every snapshot (`ldt.training.snapshots`) drives the same validation episodes (env seeds drawn from `--seed`, disjoint
from the test seeds `ldt eval` uses by default and refused where they meet the training seeds); the best mean
wins (ties: the earlier snapshot). `RUN/validation.json` holds the curve (return vs updates) and says whether
the choice is the last snapshot (the curve still rising: a longer run may do better). `RUN/selected/` is a copy of
the chosen snapshot whose config.json records the search and the validation seeds, so `ldt eval --policy
RUN/selected` refuses to test on them. Each snapshot's score is saved as it finishes: a killed search resumes.
A LeRobot run (`ldt train-lerobot ... --snapshots N`) is chosen the same way; its config.json stays LeRobot's own
(draccus reads no extra key), the search and the validation seeds go to `selected/ldt_selection.json` instead,
which `ldt eval --policy lerobot:RUN/selected` reads.
"""

from __future__ import annotations

from pathlib import Path


from ldt.env.factory import add_validation_arguments, renderer_from_args
from ldt.evaluation.checkpoint_choice import select_checkpoint


def add_arguments(parser) -> None:
    parser.add_argument("--policy", required=True, type=Path, metavar="RUN", help="a run folder with snapshots/")
    add_validation_arguments(parser, "snapshot")  # the renderer is recorded in validation.json's settings
    parser.add_argument("--world-model", default=None, metavar="ID_OR_DIR",
                        help="score the snapshots in this world model's dream (`ldt train-world-model`), started "
                             "from its held-out episodes, instead of in CarRacing: no renderer, no encoder")


def run(args) -> int:
    select_checkpoint(args.policy, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps,
                      workers=args.workers, renderer=renderer_from_args(args), device=args.device,
                      world_model=args.world_model)
    return 0


