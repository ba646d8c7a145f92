"""`ldt train {dt,bc,bc-mlp}`: train a latent policy on a latent dataset's windows, via accelerate."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from ldt.contracts import ContractError

MODEL_TYPES = ("dt", "bc", "bc-mlp")
STATE_DIR = "training_state"   # optimizer, scheduler, RNG, step: what --resume needs
CURVE_PNG = "learning_curve.png"


def model_classes(model_type: str):
    """(model class, config class, presets) for a model type."""
    if model_type == "dt":
        from ldt.dt import PRESETS, DecisionTransformer, DTConfig

        return DecisionTransformer, DTConfig, PRESETS
    if model_type in ("bc", "bc-mlp"):
        from ldt.bc import PRESETS, BCConfig, bc_model_class

        return bc_model_class(model_type), BCConfig, PRESETS
    raise ContractError(f"unknown model type {model_type!r}; choose from {', '.join(MODEL_TYPES)}")


def add_arguments(parser) -> None:
    parser.add_argument("model", choices=MODEL_TYPES, help="dt (return-conditioned), bc (transformer), bc-mlp")
    parser.add_argument("--dataset", required=True, metavar="ID_OR_DIR", help="latent dataset (Hub id or folder)")
    parser.add_argument("--out", required=True, metavar="DIR", help="checkpoint folder to write")
    parser.add_argument("--preset", choices=("tiny", "cpu", "paper"), default="paper",
                        help="number presets (paper = the DT paper's defaults)")
    parser.add_argument("--steps", type=int, help="gradient steps")
    parser.add_argument("--context", type=int, metavar="K", help="window length K")
    parser.add_argument("--batch-size", type=int)
    parser.add_argument("--lr", type=float)
    parser.add_argument("--warmup-steps", type=int)
    parser.add_argument("--hidden-size", type=int)
    parser.add_argument("--n-layer", type=int)
    parser.add_argument("--stack", type=int, help="bc-mlp: most recent states the MLP sees")
    parser.add_argument("--action-mode", choices=("continuous", "discrete"))
    parser.add_argument("--target-return", type=float,
                        help="default evaluation target recorded in the checkpoint (default: best episode return)")
    parser.add_argument("--policies", metavar="IDX,...", help="train only on these behaviour-policy indices")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--threads", type=int,
                        help="torch CPU threads (default: torch's choice; 1 is faster on a busy machine)")
    parser.add_argument("--compile", action="store_true",
                        help="torch.compile the model (on 2 CPU cores it did not pay: see scripts/bench_dt.py)")
    parser.add_argument("--resume", action="store_true", help=f"continue from DIR/{STATE_DIR}")


def _parse_policies(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise ContractError(f"--policies must be comma-separated integers, got {text!r}") from None


def run(args) -> int:
    from ldt.cli import CliError

    if args.threads:
        torch.set_num_threads(args.threads)
    overrides = {k: getattr(args, k) for k in ("steps", "context", "batch_size", "lr", "warmup_steps",
                                               "hidden_size", "n_layer", "stack", "action_mode", "seed")
                 if getattr(args, k, None) is not None}
    try:
        train(args.model, args.dataset, args.out, preset=args.preset, overrides=overrides,
              policies=_parse_policies(args.policies), target_return=args.target_return,
              resume=args.resume, compile=args.compile)
    except (ContractError, FileNotFoundError, ValueError) as err:
        raise CliError(str(err)) from None
    return 0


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
        raise ValueError(f"unknown {model_type} config field(s): {sorted(unknown)}")
    meta = episodes.meta
    returns = episodes.episode_returns()
    config = config_cls(**values)
    return replace(
        config, model_type=model_type, state_dim=episodes.latent_dim,
        dataset={"repo_id": episodes.repo_id, "revision": episodes.revision},
        encoder=dict(meta.get("encoder", {})), transform=dict(meta.get("transform", {})),
        # default conditioning: the best return seen in the training data (the DT paper's choice)
        target_return=float(target_return if target_return is not None else returns.max()),
        train_seeds=episodes.all_seeds,
    )


def train(model_type: str, dataset: str, out: str | Path, preset: str = "paper", overrides: dict | None = None,
          policies: list[int] | None = None, target_return: float | None = None, resume: bool = False,
          compile: bool = False, progress: bool = True) -> Path:
    """Train and write the checkpoint folder `out`; returns it. Raises ContractError on bad input."""
    from accelerate import Accelerator
    from accelerate.utils import ProjectConfiguration, set_seed
    from tqdm.auto import tqdm

    from ldt.windows import LatentEpisodes

    out = Path(out)
    state_dir = out / STATE_DIR
    model_cls, config_cls, _ = model_classes(model_type)
    if resume:
        if not (state_dir / "config.json").exists():
            raise ContractError(f"{out}: nothing to resume (no {STATE_DIR}/config.json)")
        saved = json.loads((state_dir / "config.json").read_text())
        if saved.get("model_type") != model_type:
            raise ContractError(f"{out}: holds a {saved.get('model_type')!r} run, not {model_type!r}")
        policies = saved.get("policies")
    elif (out / "config.json").exists() or state_dir.exists():
        raise ContractError(f"{out}: already holds a checkpoint; pass --resume or choose another --out")

    episodes = LatentEpisodes.load(dataset, policies=policies)
    if resume:
        config = config_cls(**{k: v for k, v in saved.items() if k in config_cls.__dataclass_fields__})
        # only the length of the run may change on resume
        if overrides and "steps" in overrides:
            config = replace(config, steps=int(overrides["steps"]))
        if config.state_dim != episodes.latent_dim:
            raise ContractError(f"{dataset}: latent dim {episodes.latent_dim} != the run's {config.state_dim}")
    else:
        config = build_config(model_type, episodes, preset, overrides, target_return)
        config = replace(config, policies=policies)
    if not config.encoder:
        raise ContractError(f"{dataset}: meta/ldt.json records no encoder; cannot pin the checkpoint to one")

    out.mkdir(parents=True, exist_ok=True)
    accelerator = Accelerator(log_with="tensorboard",
                              project_config=ProjectConfiguration(project_dir=str(out), logging_dir=str(out / "logs")))
    set_seed(config.seed + accelerator.process_index)
    model = model_cls(config)
    mean, std = episodes.state_stats()
    model.set_state_stats(mean, std)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    warmup = max(1, config.warmup_steps)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: min(1.0, (s + 1) / warmup))
    model, optimizer, scheduler = accelerator.prepare(model, optimizer, scheduler)
    sampler = _SamplerState(config.seed, accelerator.process_index)
    accelerator.register_for_checkpointing(sampler)
    if resume:
        accelerator.load_state(str(state_dir))
    unwrapped = accelerator.unwrap_model(model)
    forward = torch.compile(model) if compile else model
    accelerator.init_trackers("train", config={k: v for k, v in asdict(config).items()
                                               if isinstance(v, (int, float, str, bool))})

    # a mean-action predictor's loss on the same data: the "chance" level the curve is read against
    baseline = float(((episodes.actions - episodes.actions.mean(0)) ** 2).mean())
    device = accelerator.device
    bar = tqdm(total=config.steps, initial=sampler.step, desc=f"train {model_type}", unit="step",
               disable=not (progress and accelerator.is_main_process), dynamic_ncols=True,
               mininterval=2.0)
    model.train()
    running, t0, n0 = [], time.perf_counter(), sampler.step
    while sampler.step < config.steps:
        batch = episodes.sample(sampler.rng, config.batch_size, config.context, as_torch=True)
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        # loss from the wrapped model's forward, so DDP sees the call and syncs gradients
        loss = unwrapped.head.loss(forward(batch), batch["actions"], batch["mask"])
        optimizer.zero_grad(set_to_none=True)
        accelerator.backward(loss)
        grad_norm = accelerator.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        scheduler.step()
        sampler.step += 1
        running.append(loss.item())
        if sampler.step % config.log_every == 0 or sampler.step == config.steps:
            mean_loss = float(np.mean(running))
            rate = (sampler.step - n0) * config.batch_size * accelerator.num_processes / (time.perf_counter() - t0)
            sampler.history.append((sampler.step, mean_loss))
            accelerator.log({"train/loss": mean_loss, "train/loss_over_baseline": mean_loss / max(baseline, 1e-12),
                             "train/lr": scheduler.get_last_lr()[0], "train/grad_norm": float(grad_norm),
                             "train/samples_per_s": rate}, step=sampler.step)
            bar.set_postfix(loss=f"{mean_loss:.4f}", base=f"{baseline:.4f}", sps=f"{rate:.0f}")
            running = []
        bar.update(1)
        if sampler.step % config.save_every == 0 and sampler.step < config.steps:
            _save(accelerator, unwrapped, config, out, state_dir, sampler, episodes, baseline)
    bar.close()
    _save(accelerator, unwrapped, config, out, state_dir, sampler, episodes, baseline)
    accelerator.end_training()
    if accelerator.is_main_process and progress:
        final = sampler.history[-1][1] if sampler.history else float("nan")
        print(f"ldt train {model_type}: {sampler.step} steps, final loss {final:.4f} "
              f"(mean-action predictor {baseline:.4f}), checkpoint {out}")
    return out


def _save(accelerator, model, config, out: Path, state_dir: Path, sampler, episodes, baseline: float) -> None:
    accelerator.wait_for_everyone()
    accelerator.save_state(str(state_dir))
    if not accelerator.is_main_process:
        return
    (state_dir / "config.json").write_text(json.dumps(asdict(config), indent=2) + "\n")
    model.save_pretrained(out, config=asdict(config))
    write_card(out, config, episodes, sampler.history, baseline)
    plot_curve(out / CURVE_PNG, sampler.history, baseline, config.model_type)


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
    from huggingface_hub import ModelCard

    final = f"{history[-1][1]:.4f}" if history else "n/a"
    repo_id = config.dataset.get("repo_id", "")
    datasets_yaml = f"datasets:\n- {repo_id}\n" if repo_id and not Path(repo_id).exists() else ""
    kind = {"dt": "Decision Transformer (return-conditioned)", "bc": "behaviour cloning (transformer, no returns)",
            "bc-mlp": "behaviour cloning (MLP on the current state)"}[config.model_type]
    hyper = ["model_type", "context", "hidden_size", "n_layer", "n_head", "dropout", "steps", "batch_size", "lr",
             "weight_decay", "warmup_steps", "grad_clip", "action_mode"]
    hyper += {"dt": ["return_scale", "target_return"], "bc": ["tokens"], "bc-mlp": ["stack"]}[config.model_type]
    rows = "\n".join(f"| {k} | {getattr(config, k)} |" for k in hyper)
    text = f"""---
library_name: ldt
tags:
- ldt
- offline-rl
- carracing
- {config.model_type}
{datasets_yaml}---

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

## Evaluation

`ldt eval --policy <this checkpoint> --episodes 20` (env seeds disjoint from the
{len(config.train_seeds)} training seeds recorded in `config.json`).
"""
    ModelCard(text).save(out / "README.md")


__all__ = ["train", "build_config", "model_classes", "MODEL_TYPES", "add_arguments", "run"]
