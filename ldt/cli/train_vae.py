"""`ldt train-vae`: train the VAE-GAN on a raw dataset's frames; holdout PSNR / SSIM, figures, checkpoint."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ldt.core.argtypes import nonneg_int, positive_float, positive_int
from ldt.core.checked_reads import read_json
from ldt.core.config_types import check_config_types
from ldt.data.contracts import dataset_hash
from ldt.core.errors import LdtError, UsageError
from ldt.hub import resolve_dataset
from ldt.core.runs import claim
from ldt.core.precision import add_precision_argument
from ldt.models.vae import PRESETS, VAEGANConfig, preset_config
from ldt.training.vae import STATE_DIR, train_vae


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
    parser.add_argument("--frame-stride", type=positive_int, default=1,
                        help="cache every k-th training frame (consecutive frames are near duplicates)")
    parser.add_argument("--seed", type=nonneg_int, default=0)
    parser.add_argument("--split-seed", type=nonneg_int, default=None,
                        help="draws the holdout episodes (default: --seed); fix it to compare seeds on one holdout")
    parser.add_argument("--time-limit-min", type=positive_float, default=None,
                        help="stop training after this many minutes (then evaluate and save as usual)")
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="torch CPU threads (1 avoids OpenMP thrashing on a shared, loaded machine)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    parser.add_argument("--resume", action="store_true", help=f"continue from --out/{STATE_DIR}/")
    add_precision_argument(parser)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    threads = torch.get_num_threads()
    if args.threads:
        torch.set_num_threads(args.threads)
    run_ = None
    try:
        has_state = lambda d: (d / STATE_DIR / "state.pt").is_file()  # noqa: E731
        # --out is owned (ldt.core.runs); a run that died before its first save starts afresh, with or without --resume
        run_ = claim(out, "train-vae", args.resume, resumable=has_state, legacy=has_state)
        args.resume = run_.resumed
        if args.resume:
            saved = read_json(out / "config.json")
            check_config_types(saved, VAEGANConfig, out / "config.json")
            config = VAEGANConfig(**saved)
        else:
            overrides = {k: v for k, v in {"steps": args.steps, "batch_size": args.batch_size,
                                           "disc_start": args.disc_start, "latent_channels": args.latent_channels,
                                           "seed": args.seed, "variant": args.variant,
                                           "split_seed": args.split_seed, "bar_weight": args.bar_weight}.items()
                         if v is not None}
            config = preset_config(args.preset, **overrides)
        if args.resume and args.steps is not None:
            config.steps = args.steps
        try:
            resolved = resolve_dataset(args.dataset)
        except FileNotFoundError as err:
            raise UsageError(str(err)) from None
        inputs = {"dataset": {"repo_id": str(resolved.repo_id), "revision": resolved.revision,
                              "hash": dataset_hash(resolved.root)}}
        if args.resume:  # by content: another dataset would silently continue the run on other frames
            run_.check_inputs(dataset={"hash": inputs["dataset"]["hash"]})
        else:
            run_.record_inputs(**inputs)
        metrics = train_vae(resolved, out, config, resume=args.resume, device=args.device,
                            frame_stride=args.frame_stride, time_limit_s=60 * args.time_limit_min
                            if args.time_limit_min else None, precision=args.precision)
    except LdtError:
        if run_ is not None:
            run_.fail()  # a start that failed before its first save leaves no folder behind
        raise
    finally:
        torch.set_num_threads(threads)  # in-process callers (tests, reproduce) keep their setting
    h = metrics["holdout"]
    print(f"holdout PSNR {h['psnr']:.2f} dB  SSIM {h['ssim']:.4f}  ({h['frames']} frames, "
          f"{len(metrics['holdout_episodes'])} episodes)  -> {out}")
    return 0


