"""Training the VAE-GAN on a raw dataset's frames: holdout episodes, the best holdout step kept, resumable."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ldt.core.filenames import STATE_DIR
from ldt.core.atomic import atomic_files, atomic_write_text, save_pretrained_atomic
from ldt.cards.vae import FIG_PRIOR, FIG_RECON, write_vae_card
from ldt.core.checked_reads import read_json
from ldt.core.config_types import check_config_types
from ldt.data.contracts import RAW_IMAGE_KEY, check_frames_feature, dataset_hash, frames_key
from ldt.core.errors import DataError, LdtError, NonFiniteLossError, UsageError
from ldt.hub import resolve_dataset
from ldt.training.base import check_resume_length, pin_inputs
from ldt.core.runs import claim
from ldt.data.frames import EpisodeFrames, dataset_features, load_transformed, split_episodes
from ldt.core.precision import autocast, resolve_precision
from ldt.models.vae import VAEGAN, VAEGANConfig, preset_config
from ldt.core.locks import release_read
from ldt.models.vae.losses import VAEGANLoss
from ldt.models.vae.metrics import psnr, ssim




@torch.no_grad()
def evaluate(model: VAEGAN, frames: np.ndarray, batch_size: int = 256) -> dict:
    """Holdout PSNR / SSIM of posterior-mean reconstructions, on the [0, 1] model input."""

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


@dataclass
class _Training:
    """One run's training objects, shared by the step, evaluation and save functions below."""

    config: VAEGANConfig
    out: Path
    device: str
    precision: str
    model: VAEGAN
    opt_g: torch.optim.Optimizer
    opt_d: torch.optim.Optimizer
    rng: np.random.Generator
    train_eps: list[int]
    hold_eps: list[int]
    train: np.ndarray  # transformed uint8 frames, cached for the whole run
    hold_all: np.ndarray
    hold: np.ndarray  # the evaluation subset of hold_all
    loss_fn: Any
    writer: Any
    best: Best
    bar: Any
    step: int
    history: list[dict]

    def amp(self):
        return autocast(self.precision, self.device)  # weights and optimiser stay float32


def run_training(dataset: str, out: Path, preset: str, overrides: dict, resume: bool = False,
                 device: str | None = None, frame_stride: int = 1, threads: int | None = None,
                 time_limit_min: float | None = None, precision: str = "auto", image_key: str | None = None) -> dict:
    """`ldt train-vae`: claim `out`, settle the config (a resumed run's own; only its length may grow), pin the
    dataset by content, train. `overrides` with None values keep the preset's. `image_key`: the camera to
    train on (default: the dataset's frames, `observation.image` or the one `ldt import` chose)."""
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    run = None
    try:
        has_state = lambda d: (d / STATE_DIR / "state.pt").is_file()  # noqa: E731
        # a run that died before its first save starts afresh, with or without --resume
        run = claim(out, "train-vae", resume, resumable=has_state, legacy=has_state)
        steps = overrides.get("steps")
        if run.resumed:
            saved = read_json(out / "config.json")
            check_config_types(saved, VAEGANConfig, out / "config.json")
            config = VAEGANConfig(**saved)
            config.steps = steps if steps is not None else config.steps
        else:
            config = preset_config(preset, **{k: v for k, v in overrides.items() if v is not None})
        try:
            resolved = resolve_dataset(dataset)
        except FileNotFoundError as err:
            raise UsageError(str(err)) from None
        key = _image_key(resolved, image_key, config if run.resumed else None)
        config.dataset = {**resolved.record(), "image_key": key}  # a local folder by its absolute path
        pin_inputs(run, {"dataset": resolved.record(dataset_hash(resolved.root))})
        return train_vae(resolved, out, config, resume=run.resumed, device=device, frame_stride=frame_stride,
                         time_limit_s=60 * time_limit_min if time_limit_min else None, precision=precision)
    except LdtError:
        if run is not None:
            run.fail()  # a start that failed before its first save leaves no folder behind
        raise
    finally:
        torch.set_num_threads(before)  # in-process callers (tests, reproduce) keep their setting


def _image_key(resolved, asked: str | None, resumed: VAEGANConfig | None) -> str:
    """The video feature to train on; train-vae reads frames only, so any LeRobotDataset with one will do."""
    where = f"dataset {resolved.repo_id}"
    trained = (resumed.dataset or {}).get("image_key", RAW_IMAGE_KEY) if resumed is not None else None
    if trained and asked and asked != trained:
        raise UsageError(f"--resume: the run trains on {trained!r}, not --image-key {asked!r}")
    key = asked or trained or frames_key(resolved.root)
    check_frames_feature(dataset_features(resolved.root), key, where)
    return key


def train_vae(resolved, out: Path, config: VAEGANConfig, resume: bool = False, device: str | None = None,
              frame_stride: int = 1, progress: bool = True, time_limit_s: float | None = None,
              precision: str = "auto") -> dict:
    """Train on `resolved` (ldt.hub.Resolved raw dataset), write the checkpoint to `out`, return its metrics.

    The top-level checkpoint is the best holdout evaluation (config.select_metric), recorded in metrics.json
    and the card with the last step's numbers and the AE phase's (at disc_start) beside it.
    """
    t = _setup(resolved, out, config, resume, device, frame_stride, progress, precision)
    t0 = time.time()
    while t.step < config.steps:
        if time_limit_s is not None and time.time() - t0 > time_limit_s:
            t.bar.write(f"time limit reached at step {t.step}")
            break
        idx = t.rng.integers(0, len(t.train), size=config.batch_size)
        logs = _step(t, VAEGAN.to_input(t.train[idx]).to(t.device))  # (B, C, S, S) in [-1, 1]
        if t.step % config.log_every == 0 or t.step == 1:
            for k, v in logs.items():
                t.writer.add_scalar(k, v, t.step)
            t.history.append({"step": t.step, **{k: round(v, 6) for k, v in logs.items()}})
            t.bar.set_postfix(rec=f"{logs['loss/rec']:.4f}")
        # evaluate at the AE phase's end too: the adversarial phase is judged against it
        if (t.step % config.eval_every == 0 or t.step == config.steps
                or (config.adversarial and t.step == config.disc_start)):
            _evaluate_and_keep_best(t)
        if t.step % config.save_every == 0:
            _save(t)
    t.bar.close()
    return _finish(t, t0)


def _setup(resolved, out: Path, config: VAEGANConfig, resume: bool, device: str | None, frame_stride: int,
           progress: bool, precision: str) -> _Training:
    """Seed, build the model and optimisers, restore a saved state (or split the episodes), cache the frames.

    The order of the steps is the RNG consumption order; a resumed run relies on it.
    """
    from torch.utils.tensorboard import SummaryWriter
    from ldt.core.progress import progress_bar

    source = EpisodeFrames(resolved.root, key=(config.dataset or {}).get("image_key"))
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    config.dataset = {**resolved.record(), "image_key": source.key}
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
        check_resume_length(out, step, config.steps)
        train_eps, hold_eps = state["train_episodes"], state["holdout_episodes"]
        torch.set_rng_state(state["torch_rng"])
        rng.bit_generator.state = state["numpy_rng"]
    else:
        split_seed = config.seed if config.split_seed is None else config.split_seed
        train_eps, hold_eps = split_episodes(source.num_episodes, config.holdout_fraction, split_seed)
        out.mkdir(parents=True, exist_ok=True)  # claimed (ldt.core.runs) by the caller, or a fresh folder

    train, hold_all, hold = _load_frames(source, config, train_eps, hold_eps, frame_stride, progress)

    release_read(resolved.root)  # the frames are in memory: a republish of the folder may go ahead (ldt.core.locks)
    if len(train) == 0:
        raise DataError(f"dataset {resolved.repo_id}: no training frames")

    loss_fn = VAEGANLoss(config)
    writer = SummaryWriter(str(out / "logs"))
    model.train()
    best = Best.restore(state, out, config, device) if resume else Best(config.select_metric)
    bar = progress_bar(total=config.steps, initial=step, desc="train-vae", unit="step", disable=not progress)
    return _Training(config, out, device, precision, model, opt_g, opt_d, rng, train_eps, hold_eps, train,
                     hold_all, hold, loss_fn, writer, best, bar, step, history)


def _load_frames(source, config: VAEGANConfig, train_eps, hold_eps, frame_stride: int,
                 progress: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(train, hold_all, hold) transformed uint8 frames; without holdout episodes the training frames stand in."""
    # Decoding is the cost: decode every episode once, keep transformed uint8 frames for the whole run.
    train = load_transformed(source, config.obs_transform, train_eps, stride=frame_stride, progress=progress)
    if config.max_train_frames and len(train) > config.max_train_frames:
        train = train[_evenly(len(train), config.max_train_frames)]
    hold_all = load_transformed(source, config.obs_transform, hold_eps, progress=progress) if hold_eps else train
    return train, hold_all, hold_all[_evenly(len(hold_all), config.eval_frames)]


def _step(t: _Training, x: torch.Tensor) -> dict:
    """One generator update, then one discriminator update once the adversarial phase is on; the logs."""
    model, config = t.model, t.config
    model.discriminator.requires_grad_(False)  # the generator step does not train the discriminator
    with t.amp():
        g_loss, xrec, logs = t.loss_fn.generator(model, x, t.step)
    t.opt_g.zero_grad(set_to_none=True)
    g_loss.backward()
    t.opt_g.step()
    model.discriminator.requires_grad_(True)
    if config.adversarial and t.step >= config.disc_start:  # warm-up: no game until the autoencoder is decent
        with t.amp():
            d_loss, d_logs = t.loss_fn.discriminator(model, x, xrec)
        t.opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        t.opt_d.step()
        logs.update(d_logs)
    t.step += 1
    t.bar.update(1)
    if not all(math.isfinite(v) for v in logs.values()):
        # stop before any save: the last good checkpoint stays (NaN weights are never published)
        bad = ", ".join(k for k, v in logs.items() if not math.isfinite(v))
        raise NonFiniteLossError(t.step, what=f"loss ({bad})")
    return logs


def _evaluate_and_keep_best(t: _Training) -> None:
    """Evaluate on the holdout frames; the top-level checkpoint is always the best evaluation so far."""
    last = evaluate(t.model, t.hold)
    for k in ("psnr", "ssim", "rec_l1"):
        t.writer.add_scalar(f"holdout/{k}", last[k], t.step)
    if t.best.offer(t.step, last, t.model):
        save_pretrained_atomic(t.model, t.out)
    t.bar.write(f"step {t.step}: holdout PSNR {last['psnr']:.2f} dB SSIM {last['ssim']:.4f}"
                f"{'  (best so far)' if t.best.step == t.step else f'  (best: step {t.best.step})'}")


def _finish(t: _Training, t0: float) -> dict:
    """The last state (to resume), then the chosen checkpoint's metrics.json, figures and card."""
    model, config, best, step = t.model, t.config, t.best, t.step
    final_frames = t.hold_all[_evenly(len(t.hold_all), 4 * config.eval_frames)]
    last_final = evaluate(model, final_frames)
    if best.at(step) is None and best.offer(step, evaluate(model, t.hold), model):  # stopped between evaluations
        save_pretrained_atomic(model, t.out)
    _save(t)  # the last state, to resume
    model.load_state_dict(best.state)  # from here on: the chosen checkpoint
    final = last_final if best.step == step else evaluate(model, final_frames)
    metrics = {"holdout": final, "holdout_episodes": t.hold_eps, "train_episodes": len(t.train_eps),
               "train_frames": int(len(t.train)), "steps": step, "train_seconds": round(time.time() - t0, 1),
               "checkpoint": {"step": best.step, "chosen_on": f"holdout {best.metric}", "evaluations": best.evals},
               "last_step": {"step": step, **last_final}, "ae_phase": best.at(config.disc_start)
               if config.adversarial else None, "precision": resolve_precision(t.precision, t.device),
               "history": t.history}
    t.writer.add_scalar("holdout/psnr_final", final["psnr"], step)
    t.writer.close()
    save_figures(model, t.hold, t.out)
    atomic_write_text(t.out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    with atomic_files(t.out) as tmp:
        write_vae_card(tmp, config, metrics)
    return metrics


class Best:
    """The best holdout evaluation so far (by `metric`, higher is better), its weights, and every evaluation."""

    def __init__(self, metric: str):
        self.metric, self.step, self.record, self.state, self.evals = metric, None, {}, None, []

    def offer(self, step: int, record: dict, model: VAEGAN) -> bool:
        """Record an evaluation; True (and a copy of the weights kept) when it is the best so far."""
        self.evals = [e for e in self.evals if e["step"] != step] + [{"step": step, **record}]
        if self.step is not None and step != self.step and record[self.metric] <= self.record[self.metric]:
            return False
        self.step, self.record = step, dict(record)
        self.state = {k: v.detach().to("cpu", copy=True) for k, v in model.state_dict().items()}
        return True

    def at(self, step: int) -> dict | None:
        return next((e for e in self.evals if e["step"] == step), None)

    def to_dict(self) -> dict:
        return {"metric": self.metric, "step": self.step, "record": self.record, "evals": self.evals}

    @classmethod
    def restore(cls, state: dict, out: Path, config: VAEGANConfig, device) -> "Best":
        best = cls(config.select_metric)
        saved = state.get("best")
        if saved and saved["step"] is not None:
            best.step, best.record, best.evals = saved["step"], saved["record"], saved["evals"]
            best.state = VAEGAN.from_pretrained(str(out)).state_dict()  # the top level holds the best weights
        return best


def _save(t: _Training) -> None:
    """Everything needed to resume, under training_state/ (atomic); the top-level checkpoint is the best one."""
    model, out, best = t.model, t.out, t.best
    (out / STATE_DIR).mkdir(exist_ok=True)
    state = {"model": model.state_dict(), "opt_g": t.opt_g.state_dict(), "opt_d": t.opt_d.state_dict(),
             "step": t.step, "history": t.history, "train_episodes": t.train_eps, "holdout_episodes": t.hold_eps,
             "torch_rng": torch.get_rng_state(), "numpy_rng": t.rng.bit_generator.state, "best": best.to_dict()}
    tmp = out / STATE_DIR / "state.pt.tmp"
    torch.save(state, tmp)
    tmp.replace(out / STATE_DIR / "state.pt")
    if best.step is not None:
        write_vae_card(out, model.config, {"holdout": best.record, "steps": t.step, "holdout_episodes": t.hold_eps,
                                             "checkpoint": {"step": best.step, "chosen_on": f"holdout {best.metric}",
                                                            "evaluations": best.evals}})


def save_figures(model: VAEGAN, hold: np.ndarray, out: Path, n: int = 6) -> None:
    """Fig. 4 (input | reconstruction | error, indicator bars enlarged) and Fig. 5 (prior samples), as PNG."""
    from ldt.models.vae.figures import save_prior_samples, save_reconstructions  # lazy: matplotlib

    model.eval()
    gt = hold[_evenly(len(hold), n)]
    save_reconstructions(gt, model.decode_latents(model.encode_transformed(gt)), out / FIG_RECON)
    save_prior_samples(model, out / FIG_PRIOR, latents=model.encode_transformed(hold))
    model.train()
