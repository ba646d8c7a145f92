"""`ldt relabel`: QDT-style return relabelling (Yamagata et al. 2023) of a latent dataset, as a new column.

An expectile value V(s) is fitted on the latents (an MLP regressing each frame's return-to-go with the
asymmetric loss of `ldt.models.dt.expectile_loss`: tau -> 1 estimates the best return the data's policies reach
from a state). Each episode's return-to-go is then rebuilt backwards,

    R_T = r_T,    R_t = r_t + max(R_{t+1}, V(s_{t+1})),

so a step of a weak episode that leads to a state from which better drivers did well is credited with
what could be earned from there. The column is written beside the original `return_to_go` into a
derivative LeRobotDataset (lerobot's `dataset_tools.add_features` + `recompute_stats`), with the value
model's provenance in `meta/ldt.json`; `ldt train dt --rtg-column NAME` trains on it.
"""

from __future__ import annotations

import argparse

from ldt.core.argtypes import nonneg_int, open_unit, positive_int
from ldt.data.relabel_config import DEFAULT_COLUMN, ValueConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, metavar="ID_OR_DIR", help="latent dataset (Hub id or folder)")
    parser.add_argument("--out", required=True, metavar="DIR", help="derivative dataset folder to write")
    parser.add_argument("--column", default=DEFAULT_COLUMN, help=f"name of the new column (default {DEFAULT_COLUMN})")
    parser.add_argument("--expectile", type=open_unit, default=ValueConfig.expectile,
                        help="tau of the value's expectile loss (default %(default)s)")
    parser.add_argument("--value-steps", type=positive_int, default=ValueConfig.steps, help="value fit steps")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="training seed (weights, batches)")
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="torch CPU threads for the value fit (1 is faster on a busy machine)")
    parser.add_argument("--repo-id", default=None, help="the new dataset's repo id (default local/<out name>)")


def run(args) -> int:
    import torch  # here: `ldt relabel --help` imports no torch

    from ldt.data.relabel import relabel_dataset

    if args.threads:
        torch.set_num_threads(args.threads)
    value = ValueConfig(expectile=args.expectile, steps=args.value_steps, seed=args.seed)
    relabel_dataset(args.dataset, args.out, column=args.column, value=value, repo_id=args.repo_id)
    return 0


