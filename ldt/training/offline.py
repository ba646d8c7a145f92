"""The trainer of dt, bc, bc-mlp and reinformer: a latent policy on a latent dataset's windows, via accelerate.

`ldt train` (ldt.cli.train) is its command; `train(...)` is the library call (a model type registered with its own
trainer, e.g. the d3rlpy peers, is handed to it: ldt.models.registry.model_trainer).
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ldt.core.filenames import STATE_DIR
from ldt.data.contracts import ContractError
from ldt.core.errors import ConfigError, NonFiniteLossError
from ldt.models.registry import MODEL_TYPES  # noqa: F401  (re-exported: the registry of model types, a live view)
from ldt.training.base import check_resume_length, latent_inputs, pin_inputs, training_episodes
from ldt.core.runs import claim
from ldt.training.snapshots import clip_snapshots, snapshot_steps, take_snapshot

CURVE_PNG = "learning_curve.png"


def model_classes(model_type: str):
    """(model class, config class, presets) for a model type: an alias of `ldt.models.registry.model_entry`."""
    from ldt.models.registry import model_entry

    return model_entry(model_type)


class _SamplerState:
    """The window sampler's RNG, the step and the loss history, checkpointed with accelerate's state."""

    def __init__(self, seed: int, rank: int):
        self.rng = np.random.default_rng([seed, rank])
        self.step = 0
        self.history: list[tuple[int, float]] = []

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "step": self.step, "history": self.history}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.step = int(state["step"])
        self.history = [tuple(h) for h in state["history"]]


def build_config(model_type: str, episodes, preset: str = "paper", overrides: dict | None = None,
                 target_return: float | None = None):
    """The full config: class defaults <- preset <- overrides, plus provenance from the dataset."""
    _, config_cls, presets = model_classes(model_type)
    values = {**presets[preset], **(overrides or {})}
    unknown = set(values) - set(config_cls.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"unknown {model_type} config field(s): {sorted(unknown)}")
    meta = episodes.meta
    returns = episodes.episode_returns()
    config = config_cls(**values)
    if config.epochs is not None:  # a length in passes over the frames (each frame is "now" once per pass)
        config = replace(config, steps=max(1, math.ceil(config.epochs * episodes.num_frames / config.batch_size)))
    # the warm-up used is fixed here and recorded, so a resumed or lengthened run keeps its schedule
    config = replace(config, warmup_steps=config.resolved_warmup())
    return replace(
        config, model_type=model_type, state_dim=episodes.input_dim, use_state=bool(episodes.telemetry_dim),
        dataset=episodes.record(),
        encoder=dict(meta.get("encoder", {})), transform=dict(meta.get("transform", {})),
        # default conditioning: the best return seen in the training data (the DT paper's choice)
        target_return=float(target_return if target_return is not None else returns.max()),
        train_seeds=episodes.all_seeds,
    )


@dataclass
class _Training:
    """What one run trains with: built by `_setup`, stepped by `_update`, saved by `_save`."""

    out: Path
    state_dir: Path
    config: object
    episodes: object
    accelerator: object
    model: object        # as accelerate prepared it (DDP-wrapped when distributed): its parameters get stepped
    unwrapped: object    # the bare model: the trainer's hooks, save_pretrained
    forward: object      # the prepared model, or its torch.compile
    optimizer: object
    scheduler: object
    sampler: _SamplerState
    baseline: float      # a mean-action predictor's loss on the same data: the "chance" level of the curve


def train(model_type: str, dataset: str, out: str | Path, preset: str = "paper", overrides: dict | None = None,
          policies: list[int] | None = None, target_return: float | None = None, resume: bool = False,
          compile: bool = False, progress: bool = True, precision: str = "fp32",
          top_percent: float | None = None, device: str | None = None) -> Path:
    """Train and write the checkpoint folder `out`; returns it. Raises ContractError on bad input.

    `precision` ("fp32", "bf16", "auto"; see ldt.core.precision) sets the autocast of forward and loss; the
    weights, the optimiser state and the checkpoint stay float32. A resumed run keeps its recorded one.
    """
    from ldt.core.progress import progress_bar

    out = Path(out)
    from ldt.models.registry import model_trainer

    own = model_trainer(model_type)
    if own is not None:  # a model type with its own training loop (ldt.models.peers: d3rlpy's updates)
        if (overrides or {}).get("use_state"):
            raise ConfigError(f"--use-state: {model_type} does not take observation.state (dt, bc, bc-mlp and "
                              "reinformer do)")
        return own(model_type, dataset, out, preset=preset, overrides=overrides, policies=policies,
                   target_return=target_return, resume=resume, progress=progress, top_percent=top_percent)
    t = _setup(model_type, dataset, out, preset, overrides, policies, target_return, resume, compile, precision,
               top_percent, device)
    config, sampler = t.config, t.sampler
    bar = progress_bar(total=config.steps, initial=sampler.step, desc=f"train {model_type}", unit="step",
               disable=not (progress and t.accelerator.is_main_process), dynamic_ncols=True,
               mininterval=2.0)
    t.model.train()
    snaps = set(snapshot_steps(config.steps, clip_snapshots(config.steps, config.snapshots)))
    if sampler.step in snaps and sampler.step < config.steps:  # a kill between the save and its copy
        take_snapshot(out, sampler.step)
    running, parts_running, t0, n0 = [], {}, time.perf_counter(), sampler.step
    while sampler.step < config.steps:
        batch = _next_batch(t)
        try:
            loss, parts, grad_norm = _update(t, batch)
        except NonFiniteLossError:  # stop before any save: the last good checkpoint stays
            bar.close()
            raise
        running.append(loss)
        for name, value in parts.items():
            parts_running.setdefault(name, []).append(value)
        if sampler.step % config.log_every == 0 or sampler.step == config.steps:
            rate = (sampler.step - n0) * config.batch_size * t.accelerator.num_processes / (time.perf_counter() - t0)
            mean_loss = _log(t, running, parts_running, grad_norm, rate)
            bar.set_postfix(loss=f"{mean_loss:.4f}", base=f"{t.baseline:.4f}", sps=f"{rate:.0f}")
            running, parts_running = [], {}
        bar.update(1)
        if (sampler.step % config.save_every == 0 or sampler.step in snaps) and sampler.step < config.steps:
            _save(t.accelerator, t.unwrapped, config, out, t.state_dir, sampler, t.episodes, t.baseline)
            if sampler.step in snaps and t.accelerator.is_main_process:
                take_snapshot(out, sampler.step)
    bar.close()
    _finish(t, progress)
    if config.steps in snaps and t.accelerator.is_main_process:
        take_snapshot(out, config.steps)
    return out


def _load_run(model_type: str, config_cls, dataset: str, out: Path, preset: str, overrides: dict | None,
              policies: list[int] | None, target_return: float | None, resume: bool, top_percent: float | None):
    """Claim `out`, load the episodes and settle the config; (run, episodes, inputs, config). Writes nothing."""
    from ldt.core import checked_reads, config_types

    state_dir = out / STATE_DIR
    has_state = lambda d: (d / STATE_DIR / "config.json").is_file()  # noqa: E731
    # --out is owned (ldt.core.runs): a folder this verb did not make is refused before anything is read
    # create=False: a bad dataset or flag found while reading leaves no folder behind (run.create() in _setup)
    run = claim(out, f"train {model_type}", resume, resumable=has_state, legacy=has_state, create=False)
    resume = run.resumed  # a run that died before its first save starts afresh
    if resume:
        saved = checked_reads.read_json(state_dir / "config.json")
        config_types.check_config_types(saved, config_cls, state_dir / "config.json")
        if saved.get("model_type") != model_type:
            raise ContractError(f"{out}: holds a {saved.get('model_type')!r} run, not {model_type!r}")
        policies = saved.get("policies")
        top_percent = (saved.get("dataset") or {}).get("top_percent")

    use_state = bool(saved.get("use_state", False) if resume else (overrides or {}).get("use_state", False))
    imagined = (saved.get("dataset") or {}).get("imagined") if resume else (overrides or {}).pop("imagined", None)
    episodes = training_episodes(dataset, policies, top_percent, use_state, imagined)
    inputs = latent_inputs(episodes)
    from ldt.core.locks import release_read

    release_read(episodes.root)  # the data is in memory: a republish of the folder may go ahead (ldt.core.locks)
    if resume:
        # by content, not shape: another dataset or another encoder would silently mix into the run
        pin_inputs(run, inputs)
        if saved.get("encoder", {}).get("hash") not in (None, inputs["encoder"]["hash"]):
            raise ContractError(f"--resume {out}: the dataset's encoder hash {inputs['encoder']['hash'][:12]}… "
                                f"differs from the run's {saved['encoder']['hash'][:12]}…")
    rtg_column = saved.get("rtg_column", "return_to_go") if resume else (overrides or {}).get("rtg_column")
    if rtg_column and rtg_column != "return_to_go":
        from ldt.data.columns import load_rtg_column

        # the return tokens (and the default target) read this column instead of the data's own
        episodes.returns_to_go = load_rtg_column(episodes, rtg_column, where=str(dataset))
    if resume:
        config = config_cls.from_dict(saved)  # (an older run's field names upgraded)
        # only the length of the run may change on resume
        if overrides and "steps" in overrides:
            config = replace(config, steps=int(overrides["steps"]), epochs=None)
        if config.state_dim != episodes.input_dim:
            raise ContractError(f"{dataset}: input dim {episodes.input_dim} (latent {episodes.latent_dim}"
                                f"{' + observation.state' if use_state else ''}) != the run's {config.state_dim}")
    else:
        config = build_config(model_type, episodes, preset, overrides, target_return)
        config = replace(config, policies=policies)
        if top_percent is not None:  # recorded with the data it names: which episodes were trained on
            config = replace(config, dataset={**config.dataset, "top_percent": float(top_percent)})
        if imagined:
            config = replace(config, dataset={**config.dataset, "imagined": {
                k: v for k, v in episodes.imagined_source.items() if k != "root"}})
    if not config.encoder:
        raise ContractError(f"{dataset}: meta/ldt.json records no encoder; cannot pin the checkpoint to one")
    return run, episodes, inputs, config


def _setup(model_type: str, dataset: str, out: Path, preset: str, overrides: dict | None,
           policies: list[int] | None, target_return: float | None, resume: bool, compile: bool, precision: str,
           top_percent: float | None, device: str | None = None) -> _Training:
    """`_load_run`, then create the folder and build accelerator, model, optimizer; a resume restores its state."""
    from accelerate import Accelerator
    from accelerate.utils import ProjectConfiguration, set_seed

    from ldt.core import checked_reads

    model_cls, config_cls, _ = model_classes(model_type)
    run, episodes, inputs, config = _load_run(model_type, config_cls, dataset, out, preset, overrides, policies,
                                              target_return, resume, top_percent)
    resume, state_dir = run.resumed, out / STATE_DIR
    run.create()
    if not resume:
        pin_inputs(run, inputs)
    accelerator = Accelerator(log_with="tensorboard", cpu=device == "cpu",
                              project_config=ProjectConfiguration(project_dir=str(out), logging_dir=str(out / "logs")))
    if not resume:
        from ldt.core.precision import resolve_precision

        config = replace(config, precision=resolve_precision(precision, accelerator.device))
    # the order below fixes what the seeded RNGs draw (model init after set_seed): keep it for bit-identical resumes
    set_seed(config.seed + accelerator.process_index)
    model = model_cls(config)
    mean, std = episodes.state_stats()
    model.set_state_stats(mean, std)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    warmup = config.resolved_warmup()
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: min(1.0, (s + 1) / warmup))
    model, optimizer, scheduler = accelerator.prepare(model, optimizer, scheduler)
    sampler = _SamplerState(config.seed, accelerator.process_index)
    accelerator.register_for_checkpointing(sampler)
    if resume:  # restores model, optimizer, scheduler, the RNGs and the sampler (step, history)
        checked_reads.load_training_state(accelerator, state_dir)
        check_resume_length(out, sampler.step, (overrides or {}).get("steps"))
    unwrapped = accelerator.unwrap_model(model)
    forward = torch.compile(model) if compile else model
    accelerator.init_trackers("train", config={k: v for k, v in asdict(config).items()
                                               if isinstance(v, (int, float, str, bool))})
    baseline = float(((episodes.actions - episodes.actions.mean(0)) ** 2).mean())
    return _Training(out=out, state_dir=state_dir, config=config, episodes=episodes, accelerator=accelerator,
                     model=model, unwrapped=unwrapped, forward=forward, optimizer=optimizer, scheduler=scheduler,
                     sampler=sampler, baseline=baseline)


def _next_batch(t: _Training) -> dict:
    """The next training batch on the device: windows from the sampler's RNG, then the model's augmentation."""
    config, sampler = t.config, t.sampler
    batch = t.episodes.sample(sampler.rng, config.batch_size, config.window_length, as_torch=True)
    # a model's own augmentation draws from (seed, step): reproducible, and resumable with no extra state
    aug = torch.Generator().manual_seed(config.seed * 1_000_003 + sampler.step)
    batch = t.unwrapped.training_batch(batch, aug)
    return {k: v.to(t.accelerator.device, non_blocking=True) for k, v in batch.items()}


def _update(t: _Training, batch: dict) -> tuple[float, dict[str, float], torch.Tensor]:
    """One gradient step, counted in t.sampler.step; (loss, its named parts, grad norm before clipping).

    Raises NonFiniteLossError (after the step, before any save) where the loss is NaN or infinite.
    """
    from ldt.core.precision import autocast

    accelerator, unwrapped = t.accelerator, t.unwrapped
    with autocast(t.config.precision, accelerator.device):
        # loss from the wrapped model's forward, so DDP sees the call and syncs gradients
        loss, parts = unwrapped.compute_loss(t.forward(batch, **unwrapped.forward_kwargs), batch)
    t.optimizer.zero_grad(set_to_none=True)
    accelerator.backward(loss)
    grad_norm = accelerator.clip_grad_norm_(t.model.parameters(), t.config.grad_clip)
    t.optimizer.step()
    t.scheduler.step()
    t.sampler.step += 1
    value = loss.item()
    if not math.isfinite(value):
        raise NonFiniteLossError(t.sampler.step)
    return value, parts, grad_norm


def _log(t: _Training, losses: list[float], parts: dict[str, list[float]], grad_norm, rate: float) -> float:
    """Record the mean loss since the last log in the history and the trackers; returns it."""
    mean_loss = float(np.mean(losses))
    t.sampler.history.append((t.sampler.step, mean_loss))
    t.accelerator.log({"train/loss": mean_loss, "train/loss_over_baseline": mean_loss / max(t.baseline, 1e-12),
                       "train/lr": t.scheduler.get_last_lr()[0], "train/grad_norm": float(grad_norm),
                       "train/samples_per_s": rate,
                       **{f"train/{k}": float(np.mean(v)) for k, v in parts.items()}},
                      step=t.sampler.step)
    return mean_loss


def _finish(t: _Training, progress: bool) -> None:
    """The final save (state, weights, card, curve), the trackers closed, and a one-line summary."""
    _save(t.accelerator, t.unwrapped, t.config, t.out, t.state_dir, t.sampler, t.episodes, t.baseline)
    t.accelerator.end_training()
    if t.accelerator.is_main_process and progress:
        final = t.sampler.history[-1][1] if t.sampler.history else float("nan")
        print(f"ldt train {t.config.model_type}: {t.sampler.step} steps, final loss {final:.4f} "
              f"(mean-action predictor {t.baseline:.4f}), checkpoint {t.out}, TensorBoard logs {t.out / 'logs'}")


def _save(accelerator, model, config, out: Path, state_dir: Path, sampler, episodes, baseline: float) -> None:
    """Training state, then weights + card, each written to a temporary sibling and renamed into place.

    accelerate's save_state writes files one by one into its folder, so a kill there would leave a
    truncated optimizer.bin: it saves into a staging folder (one name for every rank) that is swapped in.
    """
    from ldt.core import atomic
    from ldt.core.diskfull import guard

    staging = atomic.staging_path(state_dir)
    if accelerator.is_main_process:
        shutil.rmtree(staging, ignore_errors=True)
    accelerator.wait_for_everyone()
    # a full disk mid-save: one line, the staging copy removed, the previous state and weights untouched
    with guard(state_dir, staging, kept="the previous training state and weights are kept"):
        accelerator.save_state(str(staging))
        accelerator.wait_for_everyone()
        if not accelerator.is_main_process:
            return
        (staging / "config.json").write_text(json.dumps(asdict(config), indent=2) + "\n")
        atomic.swap_in(staging, state_dir)
    with atomic.atomic_files(out) as tmp:
        model.save_pretrained(tmp, config=asdict(config))
        write_card(tmp, config, episodes, sampler.history, baseline)
        plot_curve(tmp / CURVE_PNG, sampler.history, baseline, config.model_type)


def plot_curve(path: Path, history, baseline: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    if history:
        steps, losses = zip(*history)
        ax.plot(steps, losses, label="training loss")
    ax.axhline(baseline, color="grey", ls="--", label="mean-action predictor")
    ax.set_xlabel("step")
    ax.set_ylabel("action loss")
    ax.set_yscale("log")
    ax.set_title(f"ldt train {title}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_card(out: Path, config, episodes, history, baseline: float) -> None:
    """README.md: Hub model card with YAML metadata, training data and hyperparameters."""
    from ldt.cards import save_model_card

    final = f"{history[-1][1]:.4f}" if history else "n/a"
    repo_id = config.dataset.get("repo_id", "")
    kind = {"dt": "Decision Transformer (return-conditioned)", "bc": "behaviour cloning (transformer, no returns)",
            "bc-mlp": "behaviour cloning (MLP on the current state)",
            "reinformer": "Reinformer (conditioned on its own expectile max-return prediction)",
            }.get(config.model_type, config.model_type)
    hyper = ["model_type", "context", "hidden_size", "n_layer", "n_head", "dropout", "steps", "batch_size", "lr",
             "weight_decay", "warmup_steps", "grad_clip", "action_mode", "precision", "use_state"]
    hyper += {"dt": ["return_scale", "target_return", "rtg_column"], "bc": ["tokens"], "bc-mlp": ["window"],
              "reinformer": ["return_scale", "rtg_column", "expectile", "return_loss_weight", "history_dropout",
                             "eval_contexts"]}.get(config.model_type, [])
    rows = "\n".join(f"| {k} | {getattr(config, k)} |" for k in hyper)
    val_note = ""
    if config.val_seeds:
        search = config.target_search
        val_note = (f", and from the {len(config.val_seeds)} validation seeds the target return "
                    f"{config.target_return:g} was chosen on among {search.get('candidates')} "
                    f"(validation means {search.get('means')})")
    text = f"""---
library_name: ldt
---

# ldt {config.model_type}: {kind} in a VAE-GAN's latent space (CarRacing-v3)

Trained with `ldt train {config.model_type}` on the latent dataset `{repo_id}`
(revision `{config.dataset.get('revision')}`): {episodes.num_episodes} episodes, {episodes.num_frames} frames,
behaviour policies {config.policies if config.policies is not None else 'all'}.
It expects observations encoded by the encoder `{config.encoder.get('repo_id')}`
(hash `{config.encoder.get('hash')}`) after the transform `{config.transform}`.

| hyperparameter | value |
|---|---|
{rows}

Final training loss {final} (a mean-action predictor scores {baseline:.4f}); curve in `{CURVE_PNG}`.
{config.steps} steps of batch {config.batch_size} = {config.steps * config.batch_size / episodes.num_frames:.2f}
passes over the {episodes.num_frames} frames (each pass makes every frame the window's "now" once on average).

## Evaluation

`ldt eval --policy <this checkpoint> --episodes 20` (env seeds disjoint from the
{len(config.train_seeds)} training seeds recorded in `config.json`{val_note}).
"""
    save_model_card(out, text, asdict(config))  # ldt.cards fills the Hub fields (license, base_model, ...)


__all__ = ["train", "build_config", "model_classes", "MODEL_TYPES", "STATE_DIR"]
