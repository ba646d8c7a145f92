"""`ldt train-world-model`: latent dynamics (next latent, reward, termination) learned from a latent dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from ldt.core.argtypes import positive_float, positive_int
from ldt.core.devices import add_device_argument
from ldt.core.filenames import STATE_DIR


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ldt.models.registry import world_model_types
    from ldt.models.world.configuration_world import PRESETS

    parser.add_argument("--dataset", required=True, help="latent dataset: Hub id or local folder")
    parser.add_argument("--model", choices=world_model_types(), default="world-model",
                        help="world model type (ldt.models.registry: register_world_model)")
    parser.add_argument("--out", required=True, type=Path, help="checkpoint folder to write (must not exist)")
    parser.add_argument("--preset", default="cpu", help=f"size preset (world-model: {', '.join(PRESETS)})")
    parser.add_argument("--steps", type=positive_int, help="training steps (overrides the preset)")
    parser.add_argument("--ensemble", type=positive_int, help="ensemble members (overrides the preset)")
    parser.add_argument("--history", type=positive_int, help="steps of history the model reads")
    parser.add_argument("--horizon", type=positive_int, help="open-loop steps of the multi-step loss")
    parser.add_argument("--hidden-size", type=positive_int, help="width of each member's MLP")
    parser.add_argument("--batch-size", type=positive_int, help="windows per member per step")
    parser.add_argument("--lr", type=positive_float, help="AdamW learning rate")
    parser.add_argument("--lr-final", type=positive_float,
                        help="learning rate at the last step as a fraction of --lr, cosine (1: constant)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (weights, windows, holdout episodes)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    add_device_argument(parser)
    parser.add_argument("--resume", action="store_true", help=f"continue from --out/{STATE_DIR}/")


def run(args: argparse.Namespace) -> int:
    import torch

    from ldt.training.world import train_world_model  # torch: not for --help

    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = {"steps": args.steps, "ensemble": args.ensemble, "history": args.history, "horizon": args.horizon,
                 "hidden_size": args.hidden_size, "batch_size": args.batch_size, "lr": args.lr, "lr_final": args.lr_final, "seed": args.seed}
    m = train_world_model(args.dataset, args.out, args.preset, overrides, resume=args.resume, device=args.device,
                          model_type=args.model)
    errs = m["open_loop_error"]
    one = f"one-step latent error {errs['model'][1]:.4f} (copy last {errs['copy_last'][1]:.4f})" if errs else \
        "no held-out episode long enough for open-loop errors"
    print(f"world model: {one}; reward corr {m['reward_correlation'] if m['reward_correlation'] is None else round(m['reward_correlation'], 3)}; "
          f"{m['steps']} steps, {m['cpu_seconds']} CPU-s -> {args.out} (card README.md, metrics.json, logs/)")
    return 0
