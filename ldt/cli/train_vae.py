"""`ldt train-vae`: train the VAE-GAN on a dataset's frames (any LeRobotDataset with a video key); holdout PSNR / SSIM, figures, checkpoint."""

from __future__ import annotations

import argparse
from pathlib import Path


from ldt.core.devices import add_device_argument
from ldt.core.argtypes import nonneg_int, positive_float, positive_int
from ldt.core.precision import add_precision_argument
from ldt.models.vae.configuration_vaegan import PRESETS
from ldt.core.filenames import STATE_DIR


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, help="raw dataset: Hub id or local folder")
    parser.add_argument("--out", required=True, type=Path, help="checkpoint folder to write (must not exist)")
    parser.add_argument("--preset", default="cpu", choices=list(PRESETS), help="size preset (default: cpu)")
    parser.add_argument("--steps", type=positive_int, help="total training steps (overrides the preset)")
    parser.add_argument("--batch-size", type=positive_int, help="frames per step (overrides the preset)")
    parser.add_argument("--disc-start", type=nonneg_int, help="step at which the adversarial terms switch on")
    parser.add_argument("--latent-channels", type=positive_int, help="channels c of z (D = c*h*w)")
    parser.add_argument("--variant", choices=["vaegan", "ae"], default=None,
                        help="vaegan (default) or ae: the same network and losses without the adversarial phase")
    parser.add_argument("--bar-weight", type=positive_float, default=None,
                        help="weight of the indicator bar's rows (speed, ABS, steering, gyro) in the reconstruction "
                             "loss (default 1: a plain per-pixel mean)")
    parser.add_argument("--image-key", default=None,
                        help="the video feature to train on, e.g. observation.images.front (default: the dataset's "
                             "frames: observation.image, or the camera `ldt import` chose); any LeRobotDataset will do")
    parser.add_argument("--frame-stride", type=positive_int, default=1,
                        help="cache every k-th training frame (consecutive frames are near duplicates)")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="training seed (weights, batches)")
    parser.add_argument("--split-seed", type=nonneg_int, default=None,
                        help="draws the holdout episodes (default: --seed); fix it to compare seeds on one holdout")
    parser.add_argument("--time-limit-min", type=positive_float, default=None,
                        help="stop training after this many minutes (then evaluate and save as usual)")
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="torch CPU threads (1 avoids OpenMP thrashing on a shared, loaded machine)")
    add_device_argument(parser)
    parser.add_argument("--resume", action="store_true", help=f"continue from --out/{STATE_DIR}/")
    add_precision_argument(parser)


def run(args: argparse.Namespace) -> int:
    from ldt.training.vae import run_training  # torch: not for `ldt train-vae --help`

    overrides = {"steps": args.steps, "batch_size": args.batch_size, "disc_start": args.disc_start,
                 "latent_channels": args.latent_channels, "seed": args.seed, "variant": args.variant,
                 "split_seed": args.split_seed, "bar_weight": args.bar_weight}
    metrics = run_training(args.dataset, Path(args.out), args.preset, overrides, resume=args.resume,
                           device=args.device, frame_stride=args.frame_stride, threads=args.threads,
                           time_limit_min=args.time_limit_min, precision=args.precision,
                           image_key=args.image_key)
    h = metrics["holdout"]
    print(f"holdout PSNR {h['psnr']:.2f} dB  SSIM {h['ssim']:.4f}  ({h['frames']} frames, "
          f"{len(metrics['holdout_episodes'])} episodes)  -> {args.out} (TensorBoard logs {Path(args.out) / 'logs'})")
    return 0
