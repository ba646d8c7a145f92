"""`ldt train-world-model`: the ensemble of ldt.models.world fitted to a latent dataset's transitions.

Each step every member draws its own windows (a bootstrap of the training episodes' frames) and is trained on a
one-step and an open-loop multi-step loss: from a window of real history it predicts `horizon` steps ahead, each
step reading its own earlier predictions (latents and rewards) and the real actions, as a dream will. Whole
episodes are held out; the report card (ldt.evaluation.world_report) is computed on them at the end.
"""

from __future__ import annotations

import math

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ldt.core.errors import ConfigError, DataError, UsageError
from ldt.core.filenames import STATE_DIR
from ldt.core.runs import claim
from ldt.data.frames import split_episodes
from ldt.data.imagined import require_real
from ldt.data.transitions import Transitions
from ldt.models.registry import world_model_entry
from ldt.models.world import WorldModel, WorldModelConfig
from ldt.training.base import check_resume_length, latent_inputs, pin_inputs


def _stats(data: Transitions, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    z = data.z.numpy()
    inner = rows[rows + 1 < data.end[rows]]  # rows with a next latent in the same episode
    dz = z[inner + 1] - z[inner]
    return z[rows].mean(0), z[rows].std(0), dz.std(0), float(max(np.abs(data.r.numpy()[rows]).std(), 1e-3))


def data_box(data: Transitions, rows: np.ndarray, z_mean, z_std) -> tuple[float, float, float]:
    """(lowest reward, highest reward, largest |latent - mean| / spread) over the training rows: the box a
    dream is kept in."""
    r = data.r.numpy()[rows]
    zn = np.abs((data.z.numpy()[rows] - z_mean) / np.maximum(z_std, 1e-6))
    return float(r.min()), float(r.max()), float(zn.max())


def open_loop_loss(model: WorldModel, data: Transitions, t: np.ndarray) -> tuple[torch.Tensor, dict]:
    """Loss of windows ending at rows `t` (E, B), rolled `horizon` steps open-loop; the logs' parts."""
    c = model.config
    z, a, r, m = data.history(t, c.history)                                    # (E, B, H, ...)
    total, logs = 0.0, {"nll": 0.0, "reward": 0.0, "term": 0.0}
    for k in range(c.horizon):
        now = t + k
        valid = torch.from_numpy(now < data.end[t]).float().to(z.device)       # the step is in the episode
        now = np.minimum(now, data.end[t] - 1)
        has_next = torch.from_numpy(now + 1 < data.end[t]).float().to(z.device) * valid
        out = model.members(z, a, r, m)
        target = data.z[np.minimum(now + 1, data.end[t] - 1)]
        res = (target - out["z"]) / model.dz_std
        nll = (0.5 * res.pow(2) * torch.exp(-2 * out["log_std"]) + out["log_std"]).mean(-1)
        rew = ((out["reward"] - data.r[now]) / c.reward_scale).pow(2)
        term = F.binary_cross_entropy_with_logits(out["term"], data.term[now], reduction="none")
        n, n_next = valid.sum().clamp_min(1), has_next.sum().clamp_min(1)
        parts = {"nll": (nll * has_next).sum() / n_next, "reward": (rew * valid).sum() / n,
                 "term": (term * valid).sum() / n}
        total = total + parts["nll"] + c.reward_weight * parts["reward"] + c.termination_weight * parts["term"]
        for key, value in parts.items():
            logs[key] += float(value.detach()) / c.horizon
        # slide each window one step: its newest latent and reward are the model's own, the action the real one
        nxt = np.minimum(now + 1, data.end[t] - 1)
        z = torch.cat([z[..., 1:, :], out["z"].unsqueeze(-2)], dim=-2)
        a = torch.cat([a[..., 1:, :], data.a[nxt].unsqueeze(-2)], dim=-2)
        r = torch.cat([r[..., 1:], out["reward"].unsqueeze(-1)], dim=-1)
        m = torch.cat([m[..., 1:], torch.ones_like(m[..., :1])], dim=-1)
    return total / c.horizon, logs


@dataclass
class _Run:
    model: WorldModel
    opt: torch.optim.Optimizer
    rng: np.random.Generator
    train_rows: np.ndarray
    train_eps: list[int]
    hold_eps: list[int]
    step: int = 0
    history: list = field(default_factory=list)
    cpu_seconds: float = 0.0


def _state_path(out: Path) -> Path:
    return out / STATE_DIR / "world_state.pt"


def _save_state(out: Path, run: _Run) -> None:
    from ldt.core.atomic import atomic_write

    state = ({"model": run.model.state_dict(), "opt": run.opt.state_dict(), "step": run.step,
                "history": run.history, "rng": run.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "train_episodes": run.train_eps, "holdout_episodes": run.hold_eps,
                "cpu_seconds": run.cpu_seconds, "config": run.model.config.to_dict()})
    atomic_write(_state_path(out), lambda tmp: torch.save(state, tmp))  # a kill never leaves half a state


def _setup(episodes, data: Transitions, out: Path, config: WorldModelConfig, resumed: bool, device: str) -> _Run:
    model_cls, config_cls, _ = world_model_entry(config.model_type)
    if resumed:
        state = torch.load(_state_path(out), map_location="cpu", weights_only=False)
        config = config_cls.from_dict({**state["config"], "steps": config.steps})
        check_resume_length(out, state["step"], config.steps)
        train_eps, hold_eps = state["train_episodes"], state["holdout_episodes"]
    else:
        ids = np.unique(episodes.episode_index)
        tr, ho = split_episodes(len(ids), config.holdout_fraction, config.seed)
        train_eps, hold_eps = [int(ids[i]) for i in tr], [int(ids[i]) for i in ho]
    rows = data.rows_of(train_eps)
    if len(rows) == 0:
        raise DataError(f"dataset {episodes.repo_id}: no training frames for the world model")
    torch.manual_seed(config.seed)
    if not resumed:
        *stats, scale = _stats(data, rows)
        config.reward_scale = scale
        config.reward_min, config.reward_max, config.latent_clip = data_box(data, rows, stats[0], stats[1])
    model = model_cls(config)
    if not resumed:
        model.set_stats(*stats)
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    run = _Run(model, opt, np.random.default_rng(config.seed), rows, train_eps, hold_eps)
    if resumed:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        run.step, run.history, run.cpu_seconds = state["step"], state["history"], state["cpu_seconds"]
        run.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
    return run


def _lr_at(c: WorldModelConfig, step: int) -> float:
    """Cosine from lr to lr * lr_final over the run; a function of the step alone, so a resume needs no state."""
    cos = 0.5 * (1.0 + math.cos(math.pi * min(step, c.steps) / c.steps))
    return c.lr * (c.lr_final + (1.0 - c.lr_final) * cos)


def _train_loop(run: _Run, data: Transitions, out: Path, progress: bool) -> None:
    from torch.utils.tensorboard import SummaryWriter
    from ldt.core.progress import progress_bar

    c = run.model.config
    writer = SummaryWriter(str(out / "logs"))
    bar = progress_bar(total=c.steps, initial=run.step, desc="train-world-model", unit="step", disable=not progress)
    cpu0 = time.process_time()
    while run.step < c.steps:
        t = run.train_rows[run.rng.integers(0, len(run.train_rows), size=(c.ensemble, c.batch_size))]
        loss, logs = open_loop_loss(run.model, data, t)
        for group in run.opt.param_groups:
            group["lr"] = _lr_at(c, run.step)
        run.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), 10.0)
        run.opt.step()
        run.step += 1
        if not np.isfinite(float(loss.detach())):
            raise DataError(f"world-model loss is {float(loss.detach())} at step {run.step}; lower --lr")
        bar.update(1)
        if run.step % 10 == 0 or run.step == c.steps:
            for key, value in logs.items():
                writer.add_scalar(f"loss/{key}", value, run.step)
            run.history.append({"step": run.step, **{k: round(v, 6) for k, v in logs.items()}})
            bar.set_postfix(nll=f"{logs['nll']:.3f}")
        if run.step % c.save_every == 0 and run.step < c.steps:
            run.cpu_seconds += time.process_time() - cpu0
            cpu0 = time.process_time()
            _save_state(out, run)
    run.cpu_seconds += time.process_time() - cpu0
    bar.close()
    writer.close()


def _preset_config(model_type: str, preset: str, overrides: dict) -> WorldModelConfig:
    """The registered type's config at `preset`, with `overrides` (None values left to the preset)."""
    _, config_cls, presets = world_model_entry(model_type)
    if preset not in presets:
        raise ConfigError(f"unknown {model_type} preset {preset!r}; choose from {', '.join(presets)}")
    try:
        return config_cls(**{**presets[preset], **{k: v for k, v in overrides.items() if v is not None}})
    except TypeError as err:
        raise UsageError(str(err)) from None


def train_world_model(dataset: str, out: str | Path, preset: str = "cpu", overrides: dict | None = None,
                      resume: bool = False, progress: bool = True, device: str | None = None,
                      model_type: str = "world-model") -> dict:
    """Fit a world model (a type of ldt.models.registry's world models) to latent dataset `dataset`, write the
    checkpoint and its report card to `out`."""
    from ldt.data.windows import LatentEpisodes
    from ldt.cards.world import write_world_card
    from ldt.evaluation.world_report import write_report

    out = Path(out)
    config = _preset_config(model_type, preset, overrides or {})  # a bad type or preset: before --out is claimed
    run_dir = claim(out, "train-world-model", resume, resumable=lambda d: _state_path(d).is_file())
    episodes = LatentEpisodes.load(dataset)
    require_real(episodes.meta, str(dataset), "a world model")  # dreams of dreams would learn their own errors
    pin_inputs(run_dir, latent_inputs(episodes))
    config.latent_dim = episodes.latent_dim
    config.dataset = episodes.record()
    config.encoder = dict(episodes.meta.get("encoder") or {})
    from ldt.core.devices import default_device

    device = default_device(device)
    data = Transitions.from_episodes(episodes)
    run = _setup(episodes, data, out, config, run_dir.resumed, device)
    _train_loop(run, data.to(device), out, progress)
    run.model.cpu().eval()  # the report card and the saved weights: on the CPU
    run.model.config.holdout_episodes = list(run.hold_eps)
    metrics = write_report(run.model, data, run.train_eps, run.hold_eps, out,
                           extra={"steps": run.step, "cpu_seconds": round(run.cpu_seconds, 1),
                                  "train_episodes": run.train_eps, "holdout_episodes": run.hold_eps,
                                  "history": run.history[-1:] if run.history else []})
    from ldt.core.atomic import save_pretrained_atomic

    save_pretrained_atomic(run.model, out)  # each file renamed into place whole
    from ldt.models.world.dreaming import PREFIX
    from ldt.evaluation.dream_starts import save_starts

    save_starts(out, data, run.hold_eps, PREFIX)  # a dream needs these rows only, not the whole dataset
    write_world_card(out, run.model.config, metrics)
    _save_state(out, run)
    return metrics


__all__ = ["open_loop_loss", "train_world_model"]
