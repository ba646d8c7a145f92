"""`ldt train-vae`: train the VAE-GAN on a raw dataset's frames; holdout PSNR / SSIM, figures, checkpoint."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from ldt.contracts import ContractError, check_raw_features
from ldt.vae import PRESETS, VAEGAN, VAEGANConfig, preset_config

STATE_DIR = "training_state"
FIG_RECON = "fig4_reconstructions.png"
FIG_PRIOR = "fig5_prior_samples.png"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, help="raw dataset: Hub id or local folder")
    parser.add_argument("--out", required=True, type=Path, help="checkpoint folder to write (must not exist)")
    parser.add_argument("--preset", default="cpu", choices=list(PRESETS), help="size preset (default: cpu)")
    parser.add_argument("--steps", type=int, help="total training steps (overrides the preset)")
    parser.add_argument("--batch-size", type=int, help="frames per step (overrides the preset)")
    parser.add_argument("--disc-start", type=int, help="step at which the adversarial terms switch on")
    parser.add_argument("--latent-channels", type=int, help="channels c of z (D = c*h*w)")
    parser.add_argument("--frame-stride", type=int, default=1,
                        help="cache every k-th training frame (consecutive frames are near duplicates)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-limit-min", type=float, default=None,
                        help="stop training after this many minutes (then evaluate and save as usual)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (1 avoids OpenMP thrashing on a shared, loaded machine)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    parser.add_argument("--resume", action="store_true", help=f"continue from --out/{STATE_DIR}/")


def run(args: argparse.Namespace) -> int:
    from ldt.cli import CliError
    from ldt.hub import resolve_dataset

    out = Path(args.out)
    threads = torch.get_num_threads()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        if args.resume:
            if not (out / STATE_DIR / "state.pt").exists():
                raise CliError(f"--resume: no {out / STATE_DIR / 'state.pt'} to resume from")
            config = VAEGANConfig(**json.loads((out / "config.json").read_text()))
        else:
            if out.exists():
                raise CliError(f"--out {out} already exists (use --resume to continue a run there)")
            overrides = {k: v for k, v in {"steps": args.steps, "batch_size": args.batch_size,
                                           "disc_start": args.disc_start, "latent_channels": args.latent_channels,
                                           "seed": args.seed}.items() if v is not None}
            config = preset_config(args.preset, **overrides)
        if args.resume and args.steps is not None:
            config.steps = args.steps
        try:
            resolved = resolve_dataset(args.dataset)
        except FileNotFoundError as err:
            raise CliError(str(err)) from None
        metrics = train_vae(resolved, out, config, resume=args.resume, device=args.device,
                            frame_stride=args.frame_stride, time_limit_s=60 * args.time_limit_min
                            if args.time_limit_min else None)
    except (ContractError, ValueError) as err:
        raise CliError(str(err)) from None
    finally:
        torch.set_num_threads(threads)  # in-process callers (tests, reproduce) keep their setting
    h = metrics["holdout"]
    print(f"holdout PSNR {h['psnr']:.2f} dB  SSIM {h['ssim']:.4f}  ({h['frames']} frames, "
          f"{len(metrics['holdout_episodes'])} episodes)  -> {out}")
    return 0


def split_episodes(num_episodes: int, fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Whole episodes for holdout: at least one when there are two or more, never all of them."""
    n_hold = min(max(1, round(num_episodes * fraction)), num_episodes - 1) if num_episodes > 1 else 0
    order = np.random.default_rng(seed).permutation(num_episodes)
    hold = sorted(int(e) for e in order[:n_hold])
    train = sorted(int(e) for e in order[n_hold:])
    return train, hold


@torch.no_grad()
def evaluate(model: VAEGAN, frames: np.ndarray, batch_size: int = 256) -> dict:
    """Holdout PSNR / SSIM of posterior-mean reconstructions, on the [0, 1] model input."""
    from ldt.vae.metrics import psnr, ssim

    model.eval()
    dev = next(model.parameters()).device
    ps, ss, l1 = [], [], []
    for i in range(0, len(frames), batch_size):
        x = VAEGAN.to_input(frames[i:i + batch_size]).to(dev)
        xrec, _, _ = model(x, sample=False)
        a, b = (x + 1) / 2, ((xrec.clamp(-1, 1) + 1) / 2)
        ps.append(psnr(a, b).clamp(max=100.0))
        ss.append(ssim(a, b))
        l1.append((x - xrec).abs().flatten(1).mean(1))
    model.train()
    return {"psnr": float(torch.cat(ps).mean()), "ssim": float(torch.cat(ss).mean()),
            "rec_l1": float(torch.cat(l1).mean()), "frames": int(len(frames))}


def _evenly(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, num=min(n, k)).round().astype(int)) if n else np.zeros(0, int)


def train_vae(resolved, out: Path, config: VAEGANConfig, resume: bool = False, device: str | None = None,
              frame_stride: int = 1, progress: bool = True, time_limit_s: float | None = None) -> dict:
    """Train on `resolved` (ldt.hub.Resolved raw dataset), write the checkpoint to `out`, return its metrics."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from ldt.frames import EpisodeFrames, dataset_features, load_transformed
    from ldt.vae.losses import VAEGANLoss

    check_raw_features(dataset_features(resolved.root), where=f"dataset {resolved.repo_id}")
    source = EpisodeFrames(resolved.root)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    config.dataset = {"repo_id": resolved.repo_id, "revision": resolved.revision}
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)

    model = VAEGAN(config).to(device)
    opt_g = torch.optim.Adam(list(model.encoder.parameters()) + list(model.decoder.parameters()),
                             lr=config.lr, betas=config.betas)
    opt_d = torch.optim.Adam(model.discriminator.parameters(), lr=config.disc_lr, betas=config.betas)
    step, history = 0, []
    if resume:
        state = torch.load(out / STATE_DIR / "state.pt", map_location=device, weights_only=False)
        model.load_state_dict(state["model"])
        opt_g.load_state_dict(state["opt_g"])
        opt_d.load_state_dict(state["opt_d"])
        step, history = state["step"], state["history"]
        train_eps, hold_eps = state["train_episodes"], state["holdout_episodes"]
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = state["numpy_rng"]
    else:
        train_eps, hold_eps = split_episodes(source.num_episodes, config.holdout_fraction, config.seed)
        out.mkdir(parents=True)

    # Decoding is the cost: decode every episode once, keep transformed uint8 frames for the whole run.
    train = load_transformed(source, config.obs_transform, train_eps, stride=frame_stride, progress=progress)
    if config.max_train_frames and len(train) > config.max_train_frames:
        train = train[_evenly(len(train), config.max_train_frames)]
    hold_all = load_transformed(source, config.obs_transform, hold_eps, progress=progress) if hold_eps else train
    hold = hold_all[_evenly(len(hold_all), config.eval_frames)]
    if len(train) == 0:
        raise ValueError(f"dataset {resolved.repo_id}: no training frames")

    loss_fn = VAEGANLoss(config)
    writer = SummaryWriter(str(out / "logs"))
    model.train()
    last = {}
    bar = tqdm(total=config.steps, initial=step, desc="train-vae", unit="step", disable=not progress)
    t0 = time.time()
    while step < config.steps:
        if time_limit_s is not None and time.time() - t0 > time_limit_s:
            bar.write(f"time limit reached at step {step}")
            break
        idx = rng.integers(0, len(train), size=config.batch_size)
        x = VAEGAN.to_input(train[idx]).to(device)  # (B, C, S, S) in [-1, 1]

        model.discriminator.requires_grad_(False)  # the generator step does not train the discriminator
        g_loss, xrec, logs = loss_fn.generator(model, x, step)
        opt_g.zero_grad(set_to_none=True)
        g_loss.backward()
        opt_g.step()
        model.discriminator.requires_grad_(True)
        if step >= config.disc_start:  # warm-up: no adversarial game until the autoencoder is decent
            d_loss, d_logs = loss_fn.discriminator(model, x, xrec)
            opt_d.zero_grad(set_to_none=True)
            d_loss.backward()
            opt_d.step()
            logs.update(d_logs)
        step += 1
        bar.update(1)
        if not all(math.isfinite(v) for v in logs.values()):
            raise FloatingPointError(f"train-vae: non-finite loss at step {step}: {logs}")
        if step % config.log_every == 0 or step == 1:
            for k, v in logs.items():
                writer.add_scalar(k, v, step)
            history.append({"step": step, **{k: round(v, 6) for k, v in logs.items()}})
            bar.set_postfix(rec=f"{logs['loss/rec']:.4f}")
        if step % config.eval_every == 0 or step == config.steps:
            last = evaluate(model, hold)
            for k in ("psnr", "ssim", "rec_l1"):
                writer.add_scalar(f"holdout/{k}", last[k], step)
            bar.write(f"step {step}: holdout PSNR {last['psnr']:.2f} dB SSIM {last['ssim']:.4f}")
        if step % config.save_every == 0:
            _save(model, opt_g, opt_d, out, step, history, train_eps, hold_eps, rng, last)
    bar.close()

    final = evaluate(model, hold_all[_evenly(len(hold_all), 4 * config.eval_frames)])
    metrics = {"holdout": final, "holdout_episodes": hold_eps, "train_episodes": len(train_eps),
               "train_frames": int(len(train)), "steps": step, "train_seconds": round(time.time() - t0, 1),
               "history": history}
    writer.add_scalar("holdout/psnr_final", final["psnr"], step)
    writer.close()
    save_figures(model, hold, out)
    _save(model, opt_g, opt_d, out, step, history, train_eps, hold_eps, rng, final)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    write_model_card(out, config, metrics)
    return metrics


def _save(model, opt_g, opt_d, out: Path, step, history, train_eps, hold_eps, rng, metrics) -> None:
    """The checkpoint at top level, and everything needed to resume under training_state/ (atomic)."""
    model.save_pretrained(out)
    (out / STATE_DIR).mkdir(exist_ok=True)
    state = {"model": model.state_dict(), "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(),
             "step": step, "history": history, "train_episodes": train_eps, "holdout_episodes": hold_eps,
             "torch_rng": torch.get_rng_state(), "numpy_rng": rng.bit_generator.state}
    tmp = out / STATE_DIR / "state.pt.tmp"
    torch.save(state, tmp)
    tmp.replace(out / STATE_DIR / "state.pt")
    if metrics:
        write_model_card(out, model.config, {"holdout": metrics, "steps": step, "holdout_episodes": hold_eps})


def save_figures(model: VAEGAN, hold: np.ndarray, out: Path, n: int = 8) -> None:
    """Fig. 4 (ground truth | reconstruction) and Fig. 5 (samples from the prior), as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model.eval()
    gt = hold[_evenly(len(hold), n)]
    with torch.no_grad():
        rec = model.decode_latents(model.encode_transformed(gt))
    cmap = "gray" if gt.shape[-1] == 1 else None
    fig, axes = plt.subplots(2, len(gt), figsize=(1.6 * len(gt), 3.4), squeeze=False)
    for i in range(len(gt)):
        for row, img in ((0, gt[i]), (1, rec[i])):
            axes[row, i].imshow(img.squeeze(-1) if cmap else img, cmap=cmap, vmin=0, vmax=255)
            axes[row, i].axis("off")
    axes[0, 0].set_title("ground truth", fontsize=8, loc="left")
    axes[1, 0].set_title("reconstruction", fontsize=8, loc="left")
    fig.tight_layout()
    fig.savefig(out / FIG_RECON, dpi=100)
    plt.close(fig)

    samples = model.sample_prior(16, generator=torch.Generator().manual_seed(0))
    fig, axes = plt.subplots(4, 4, figsize=(6, 6))
    for ax, img in zip(axes.flat, samples):
        ax.imshow(img.squeeze(-1) if cmap else img, cmap=cmap, vmin=0, vmax=255)
        ax.axis("off")
    fig.suptitle("VAE-GAN: samples from the prior z ~ N(0, I)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / FIG_PRIOR, dpi=100)
    plt.close(fig)
    model.train()


def write_model_card(out: Path, config: VAEGANConfig, metrics: dict) -> None:
    h = metrics["holdout"]
    ds = (config.dataset or {}).get("repo_id", "unknown")
    c, hh, w = config.latent_shape
    t = config.obs_transform
    card = f"""---
library_name: ldt
tags:
- vae-gan
- carracing
- representation-learning
datasets:
- {ds}
model-index:
- name: vaegan
  results:
  - task:
      type: image-reconstruction
    dataset:
      name: {ds}
      type: {ds}
    metrics:
    - type: psnr
      value: {h['psnr']:.3f}
      name: holdout PSNR (dB)
    - type: ssim
      value: {h['ssim']:.4f}
      name: holdout SSIM
---

# VAE-GAN encoder for CarRacing (ldt)

Convolutional VAE-GAN (seed paper Sec. 4.2): observations {t.size}x{t.size} {"grayscale" if t.grayscale else "RGB"}
-> latent z of shape {c}x{hh}x{w} (stored flat, D = {c * hh * w}), trained with {config.rec_loss.upper()}
reconstruction + {config.perceptual} perceptual loss + KL (weight {config.kl_weight}) + PatchGAN
{config.disc_loss} adversarial loss (from step {config.disc_start}, adaptive weight x {config.disc_weight}).

- Training data: `{ds}` (revision `{(config.dataset or {}).get('revision')}`)
- Steps: {metrics.get('steps')}, batch size {config.batch_size}
- Holdout (whole episodes {metrics.get('holdout_episodes')}): **PSNR {h['psnr']:.2f} dB, SSIM {h['ssim']:.4f}**
  on {h['frames']} frames of the {t.size}x{t.size} model input.

![reconstructions]({FIG_RECON})
![prior samples]({FIG_PRIOR})

## Use

```python
from ldt.vae import VAEGAN
vae = VAEGAN.from_pretrained("PATH_OR_ID")
z = vae.encode_frames(frames)  # (N, 96, 96, 3) uint8 env frames -> (N, {c * hh * w}) float32 posterior means
```
or `ldt encode --dataset RAW --vae PATH_OR_ID --out LATENT_DIR`.
"""
    (out / "README.md").write_text(card)
