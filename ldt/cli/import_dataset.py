"""`ldt import`: any LeRobotDataset v3.0 (Hub id or folder) as an ldt raw dataset (the work is in ldt.data.importing)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="SRC_ID_OR_DIR", help="a LeRobotDataset v3.0: Hub id[@rev] or local folder")
    parser.add_argument("--out", required=True, type=Path, help="raw dataset folder to write (must not exist)")
    parser.add_argument("--image-key", default=None,
                        help="the camera to train on, e.g. observation.images.front (default: the only video "
                             "feature; required when there are several)")
    parser.add_argument("--reward-key", default="next.reward", help="the column holding each step's reward")
    parser.add_argument("--done-key", default=None,
                        help="the column marking an episode's last frame (default: next.done if present, "
                             "else each episode's last frame)")
    parser.add_argument("--policy-key", default=None,
                        help="a column telling which behaviour policy acted (default: one policy, index 0)")
    parser.add_argument("--repo-id", default=None, help="repo id recorded in the new dataset (default: local/<out name>)")


def run(args: argparse.Namespace) -> int:
    from ldt.core.errors import ContractError, UsageError
    from ldt.data.importing import import_dataset  # lerobot: not for `ldt import --help`

    try:
        info = import_dataset(args.source, args.out, image_key=args.image_key, reward_key=args.reward_key,
                              done_key=args.done_key, policy_key=args.policy_key, repo_id=args.repo_id)
    except (ContractError, FileNotFoundError, FileExistsError) as err:
        raise UsageError(str(err)) from None
    print(f"imported {info['episodes']} episodes, {info['frames']} frames at {info['fps']} fps, frames from "
          f"{info['image_key']}; ldt added {', '.join(info['filled']) or 'nothing'} -> {info['out']}")
    return 0
