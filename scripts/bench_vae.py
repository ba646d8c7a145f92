"""Benchmark the VAE-GAN in float32 and under bf16 autocast, side by side in one process: training steps/s
(AE phase and adversarial phase) and encoder frames/s (what `ldt encode` and online evaluation pay).

    python scripts/bench_vae.py [--preset cpu] [--batch-size 32] [--repeats 5] [--steps 4] [--threads 1]

Precisions alternate within each repeat (order flipped every repeat), so load on a shared machine hits
both alike; the table gives the median and the range over repeats, and the per-repeat bf16/fp32 ratio.
Speed does not depend on the weights or the pixels, so an untrained model on random frames is used.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def _time_train(model, loss_fn, opt_g, opt_d, x, steps: int, step0: int, precision: str) -> float:
    """Seconds per training step (generator + discriminator when step0 >= disc_start)."""
    from ldt.core.precision import autocast

    t = time.perf_counter()
    for i in range(steps):
        model.discriminator.requires_grad_(False)
        with autocast(precision, "cpu"):
            g, xrec, _ = loss_fn.generator(model, x, step0 + i)
        opt_g.zero_grad(set_to_none=True)
        g.backward()
        opt_g.step()
        model.discriminator.requires_grad_(True)
        if step0 >= model.config.disc_start:
            with autocast(precision, "cpu"):
                d, _ = loss_fn.discriminator(model, x, xrec)
            opt_d.zero_grad(set_to_none=True)
            d.backward()
            opt_d.step()
    return (time.perf_counter() - t) / steps


def _time_encode(model, frames: np.ndarray, batch_size: int, precision: str) -> float:
    from ldt.core.precision import autocast

    t = time.perf_counter()
    with autocast(precision, "cpu"):
        model.encode_transformed(frames, batch_size=batch_size)
    return len(frames) / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu")
    p.add_argument("--batch-size", type=int, default=None, help="training batch (default: the preset's)")
    p.add_argument("--steps", type=int, default=4, help="training steps timed per measurement")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--encode-frames", type=int, default=1024)
    p.add_argument("--encode-batch", type=int, default=256)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    from ldt.core.precision import native_bf16
    from ldt.models.vae import VAEGAN, preset_config
    from ldt.models.vae.losses import VAEGANLoss

    cfg = preset_config(args.preset, **({"batch_size": args.batch_size} if args.batch_size else {}))
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    s, c = cfg.obs_transform.size, cfg.obs_transform.channels
    x = VAEGAN.to_input(rng.integers(0, 256, (cfg.batch_size, s, s, c), dtype=np.uint8))
    frames = rng.integers(0, 256, (args.encode_frames, s, s, c), dtype=np.uint8)
    model = VAEGAN(cfg)
    loss_fn = VAEGANLoss(cfg)
    opt_g = torch.optim.Adam(list(model.encoder.parameters()) + list(model.decoder.parameters()), lr=1e-5)
    opt_d = torch.optim.Adam(model.discriminator.parameters(), lr=1e-5)
    precisions = ("fp32", "bf16")
    for prec in precisions:  # warm-up: oneDNN picks and caches its kernels on the first calls
        _time_train(model, loss_fn, opt_g, opt_d, x, 1, cfg.disc_start, prec)
        _time_encode(model, frames[:args.encode_batch], args.encode_batch, prec)

    res = {k: {p_: [] for p_ in precisions} for k in ("ae_steps_per_s", "adv_steps_per_s", "encode_frames_per_s")}
    for r in range(args.repeats):
        for prec in (precisions if r % 2 == 0 else precisions[::-1]):
            res["ae_steps_per_s"][prec].append(1 / _time_train(model, loss_fn, opt_g, opt_d, x, args.steps, 0, prec))
            res["adv_steps_per_s"][prec].append(
                1 / _time_train(model, loss_fn, opt_g, opt_d, x, args.steps, cfg.disc_start, prec))
            res["encode_frames_per_s"][prec].append(_time_encode(model, frames, args.encode_batch, prec))

    print(f"VAE-GAN preset {args.preset} (channels {cfg.channels}, batch {cfg.batch_size}), torch threads "
          f"{torch.get_num_threads()}, native bf16: {native_bf16('cpu')}, {args.repeats} repeats")
    print("| measure | fp32 median [min, max] | bf16 median [min, max] | bf16 / fp32 per repeat: median [min, max] |")
    print("|---|---|---|---|")
    summary = {"preset": args.preset, "batch_size": cfg.batch_size, "threads": torch.get_num_threads(),
               "native_bf16": native_bf16("cpu"), "raw": res}
    for key, vals in res.items():
        a, b = np.array(vals["fp32"]), np.array(vals["bf16"])
        ratio = b / a
        summary[key] = {"fp32": float(np.median(a)), "bf16": float(np.median(b)), "ratio": float(np.median(ratio)),
                        "ratio_range": [float(ratio.min()), float(ratio.max())]}
        print(f"| {key} | {np.median(a):.2f} [{a.min():.2f}, {a.max():.2f}] | {np.median(b):.2f} "
              f"[{b.min():.2f}, {b.max():.2f}] | {np.median(ratio):.2f}x [{ratio.min():.2f}, {ratio.max():.2f}] |")
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
