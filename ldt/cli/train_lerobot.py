"""`ldt train-lerobot act`: LeRobot's own trainer (`lerobot-train`) on a raw ldt dataset, at a preset size.

It runs the unchanged `lerobot-train` command (printed first), with ldt's sizes for a CPU and no network
(no pretrained backbone, no wandb, no Hub push); the result is a LeRobot checkpoint that
`ldt eval --policy lerobot:OUT` scores in ldt's protocol. `ldt benchmark` trains its LeRobot rows with it.
`--resume` continues from the last saved checkpoint (lerobot-train's own `--resume`). `--snapshots N` keeps
N log-spaced policies (steps/2^(N-1), ..., steps) as OUT/snapshots/step-*/, like `ldt train --snapshots`, for
`ldt select-checkpoint`: lerobot-train then saves every steps/2^(N-1) steps and each snapshot is a copy of the
`pretrained_model` of its checkpoint.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ldt.core.argtypes import positive_int, nonneg_int
from ldt.core.errors import DataError, UsageError
from ldt.data.contracts import STATE_KEY, check_ldt_dataset

from ldt.training.lerobot import (CHECKPOINT, PRESETS, claim_lerobot_out, lerobot_train_command, run_lerobot_train,
                                  take_snapshots)


def _check_dataset(dataset: Path) -> None:
    import json

    check_ldt_dataset(dataset, "raw")  # an ldt raw dataset (video frames), refused with one line otherwise
    features = json.loads((dataset / "meta" / "info.json").read_text())["features"]
    if STATE_KEY not in features:  # LeRobot's policies index batch["observation.state"]
        raise DataError(f"{dataset}: no {STATE_KEY}; collected before ldt recorded telemetry, lerobot-train "
                        "cannot train on it (collect it again)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("policy", choices=list(PRESETS), help="LeRobot policy type")
    parser.add_argument("--dataset", type=Path, required=True, help="a raw ldt dataset folder (`ldt collect`)")
    parser.add_argument("--out", type=Path, required=True, help="lerobot-train's output dir")
    parser.add_argument("--steps", type=positive_int, required=True, help="lerobot-train optimisation steps")
    parser.add_argument("--batch-size", type=positive_int, default=64, help="frames per step")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="lerobot-train's --seed (init, sampling)")
    parser.add_argument("--preset", choices=["tiny", "cpu"], default="cpu", help="the policy's size")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch threads (OMP_NUM_THREADS)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT's last checkpoint")
    parser.add_argument("--snapshots", type=positive_int, default=None, metavar="N",
                        help="keep N log-spaced policies as OUT/snapshots/ (for ldt select-checkpoint)")
    parser.add_argument("--lerobot-arg", action="append", default=[], metavar="--KEY=VALUE",
                        help="one more lerobot-train argument (repeatable), e.g. --lerobot-arg=--policy.kl_weight=1")


def run(args) -> int:
    dataset, out = args.dataset.resolve(), args.out.resolve()
    if not (dataset / "meta" / "info.json").is_file():
        raise UsageError(f"--dataset {args.dataset}: not a LeRobotDataset folder (no meta/info.json)")
    _check_dataset(dataset)
    bad = [a for a in args.lerobot_arg if not a.startswith("--")]
    if bad:
        raise UsageError(f"--lerobot-arg {bad[0]!r}: expected --KEY=VALUE")
    if claim_lerobot_out(out, args.resume):
        last = out / CHECKPOINT / "train_config.json"
        cmd = [str(Path(sys.executable).parent / "lerobot-train"), f"--config_path={last}", "--resume=true"]
    else:
        cmd = lerobot_train_command(args.policy, dataset, out, args.steps, args.batch_size, args.seed, args.preset,
                                    args.lerobot_arg, args.snapshots or 0)
    run_lerobot_train(cmd, out, args.threads)
    if args.snapshots:
        take_snapshots(out, args.steps, args.snapshots)
    print(f"[train-lerobot] {args.policy}: {out / CHECKPOINT} (ldt eval --policy lerobot:{out})")
    return 0


