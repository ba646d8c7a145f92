"""`ldt train {dt,bc,bc-mlp,reinformer}`: train a latent policy on a latent dataset's windows, via accelerate."""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ldt.argtypes import finite_float, nonneg_float, nonneg_int, positive_float, positive_int
from ldt.contracts import ContractError
from ldt.errors import ConfigError, NonFiniteLossError
from ldt.models import MODEL_TYPES  # the registry of model types (ldt.models), a live view
from ldt.precision import add_precision_argument
from ldt.select_target import DEFAULT_VAL_SEED, parse_candidates, select_target  # noqa: F401  (re-exported)
from ldt.snapshots import snapshot_steps, take_snapshot

STATE_DIR = "training_state"   # optimizer, scheduler, RNG, step: what --resume needs
CURVE_PNG = "learning_curve.png"


def model_classes(model_type: str):
    """(model class, config class, presets) for a model type: an alias of `ldt.models.model_entry`."""
    from ldt.models import model_entry

    return model_entry(model_type)


def add_arguments(parser) -> None:
    parser.add_argument("model", choices=MODEL_TYPES, help="dt (return-conditioned), bc (transformer), bc-mlp, "
                        "reinformer (DT conditioned on its own max-return prediction)")
    parser.add_argument("--dataset", required=True, metavar="ID_OR_DIR", help="latent dataset (Hub id or folder)")
    parser.add_argument("--out", required=True, metavar="DIR", help="checkpoint folder to write")
    parser.add_argument("--preset", choices=("tiny", "cpu", "paper"), default="paper",
                        help="number presets (paper = the DT paper's defaults)")
    parser.add_argument("--steps", type=positive_int, help="gradient steps")
    parser.add_argument("--epochs", type=positive_float,
                        help="instead of --steps: passes over the dataset's frames (steps = epochs x frames / batch)")
    parser.add_argument("--context", type=positive_int, metavar="K", help="window length K")
    parser.add_argument("--batch-size", type=positive_int)
    parser.add_argument("--lr", type=positive_float)
    parser.add_argument("--warmup-steps", type=nonneg_int, help="linear lr warm-up steps (default: --warmup-fraction)")
    parser.add_argument("--warmup-fraction", type=nonneg_float, help="warm-up as a fraction of the steps (default 0.1)")
    parser.add_argument("--hidden-size", type=positive_int)
    parser.add_argument("--n-layer", type=positive_int)
    parser.add_argument("--stack", type=positive_int, help="bc-mlp: most recent states the MLP sees")
    parser.add_argument("--action-mode", choices=("continuous", "discrete"))
    parser.add_argument("--target-return", type=finite_float,
                        help="default evaluation target recorded in the checkpoint (default: best episode return)")
    parser.add_argument("--policies", metavar="IDX,...", help="train only on these behaviour-policy indices")
    parser.add_argument("--top-percent", type=positive_float, metavar="X",
                        help="train only on the best X%% of episodes by return (filtered BC: CORL's 10%%-BC is 10)")
    parser.add_argument("--rtg-column", metavar="NAME",
                        help="dataset column the return tokens read (default return_to_go; e.g. one that "
                             "`ldt relabel` wrote)")
    parser.add_argument("--use-state", action="store_true",
                        help="also feed the car's telemetry (the dataset's observation.state: speed, wheel speeds, "
                             "steering, angular velocity) with each latent; off by default (the paper's latent-only "
                             "input)")
    parser.add_argument("--expectile", type=float, help="reinformer: tau of the max-return expectile (default 0.99)")
    parser.add_argument("--history-dropout", type=float,
                        help="reinformer: probability a training window keeps only its last L steps (Elastic DT)")
    parser.add_argument("--eval-contexts", metavar="K1,K2,...",
                        help="reinformer: history lengths searched at each evaluation step (Elastic DT)")
    parser.add_argument("--select-target", metavar="R1,R2,...",
                        help="after training, choose the evaluation target return among these on validation seeds "
                             "(recorded in config.json; `ldt eval` then refuses those seeds)")
    parser.add_argument("--val-episodes", type=positive_int, default=5,
                        help="validation episodes per --select-target candidate")
    parser.add_argument("--val-seed", type=nonneg_int, default=None,
                        help=f"draws the validation env seeds (default {DEFAULT_VAL_SEED}, not eval's default)")
    parser.add_argument("--val-max-steps", type=positive_int, default=None, help="cut validation episodes at T steps")
    parser.add_argument("--seed", type=nonneg_int)
    parser.add_argument("--snapshots", type=nonneg_int, metavar="N",
                        help="keep N log-spaced checkpoints (steps/2^(N-1) ... steps) in DIR/snapshots/ for "
                             "`ldt select-checkpoint`")
    parser.add_argument("--threads", type=positive_int,
                        help="torch CPU threads (default: torch's choice; 1 is faster on a busy machine)")
    parser.add_argument("--compile", action="store_true",
                        help="torch.compile the model (on 2 CPU cores it did not pay: see scripts/bench_dt.py)")
    parser.add_argument("--resume", action="store_true", help=f"continue from DIR/{STATE_DIR}")
    add_precision_argument(parser, default="fp32")


def _parse_floats(text: str | None, flag: str, kind=float) -> list | None:
    if not text:
        return None
    try:
        return [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ContractError(f"{flag} must be comma-separated numbers, got {text!r}") from None


def _parse_policies(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise ContractError(f"--policies must be comma-separated integers, got {text!r}") from None


def run(args) -> int:
    from ldt.errors import UsageError as CliError  # library code does not import the CLI

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.steps is not None and args.epochs is not None:
        raise CliError("give --steps or --epochs, not both")
    overrides = {k: getattr(args, k) for k in ("steps", "epochs", "context", "batch_size", "lr", "warmup_steps",
                                               "warmup_fraction", "hidden_size", "n_layer", "stack", "action_mode",
                                               "seed", "rtg_column", "expectile", "history_dropout", "snapshots")
                 if getattr(args, k, None) is not None}
    if getattr(args, "use_state", False):
        overrides["use_state"] = True
    if args.eval_contexts:
        overrides["eval_contexts"] = _parse_floats(args.eval_contexts, "--eval-contexts", int)
    candidates = parse_candidates(args.select_target, "--select-target") if args.select_target else None
    if candidates and args.model != "dt":  # bc ignores returns; reinformer predicts its own conditioning
        raise CliError(f"--select-target applies to dt only ({args.model} is not conditioned on a target)")
    try:
        out = train(args.model, args.dataset, args.out, preset=args.preset, overrides=overrides,
                    policies=_parse_policies(args.policies), target_return=args.target_return,
                    resume=args.resume, compile=args.compile, precision=args.precision,
                    top_percent=args.top_percent)
        if candidates:
            select_target(out, candidates, episodes=args.val_episodes,
                          seed=DEFAULT_VAL_SEED if args.val_seed is None else args.val_seed,
                          max_steps=args.val_max_steps)
    except FileNotFoundError as err:  # LdtErrors reach the CLI as they are; other errors are bugs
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
        dataset={"repo_id": episodes.repo_id, "revision": episodes.revision},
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
          top_percent: float | None = None) -> Path:
    """Train and write the checkpoint folder `out`; returns it. Raises ContractError on bad input.

    `precision` ("fp32", "bf16", "auto"; see ldt.precision) sets the autocast of forward and loss; the
    weights, the optimiser state and the checkpoint stay float32. A resumed run keeps its recorded one.
    """
    from tqdm.auto import tqdm

    out = Path(out)
    model_cls, _, _ = model_classes(model_type)
    if hasattr(model_cls, "train_checkpoint"):  # a model type with its own trainer (ldt.peers: d3rlpy's updates)
        if (overrides or {}).get("use_state"):
            raise ConfigError(f"--use-state: {model_type} does not take observation.state (dt, bc, bc-mlp and "
                              "reinformer do)")
        return model_cls.train_checkpoint(model_type, dataset, out, preset=preset, overrides=overrides,
                                          policies=policies, target_return=target_return, resume=resume,
                                          progress=progress, top_percent=top_percent)
    t = _setup(model_type, dataset, out, preset, overrides, policies, target_return, resume, compile, precision,
               top_percent)
    config, sampler = t.config, t.sampler
    bar = tqdm(total=config.steps, initial=sampler.step, desc=f"train {model_type}", unit="step",
               disable=not (progress and t.accelerator.is_main_process), dynamic_ncols=True,
               mininterval=2.0)
    t.model.train()
    snaps = set(snapshot_steps(config.steps, config.snapshots))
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
    from ldt.windows import LatentEpisodes

    from ldt import runs

    state_dir = out / STATE_DIR
    has_state = lambda d: (d / STATE_DIR / "config.json").is_file()  # noqa: E731
    # --out is owned (ldt.runs): a folder this verb did not make is refused before anything is read
    # create=False: a bad dataset or flag found while reading leaves no folder behind (run.create() in _setup)
    run = runs.claim(out, f"train {model_type}", resume, resumable=has_state, legacy=has_state, create=False)
    resume = run.resumed  # a run that died before its first save starts afresh
    if resume:
        saved = runs.read_json(state_dir / "config.json")
        runs.check_config_types(saved, config_cls, state_dir / "config.json")
        if saved.get("model_type") != model_type:
            raise ContractError(f"{out}: holds a {saved.get('model_type')!r} run, not {model_type!r}")
        policies = saved.get("policies")
        top_percent = (saved.get("dataset") or {}).get("top_percent")

    use_state = bool(saved.get("use_state", False) if resume else (overrides or {}).get("use_state", False))
    episodes = LatentEpisodes.load(dataset, policies=policies, top_percent=top_percent, use_state=use_state)
    inputs = _inputs(episodes)
    from ldt.locks import release_read

    release_read(episodes.root)  # the data is in memory: a republish of the folder may go ahead (ldt.locks)
    if resume:
        # by content, not shape: another dataset or another encoder would silently mix into the run
        run.check_inputs(**{k: {"hash": v["hash"]} for k, v in inputs.items()})
        if saved.get("encoder", {}).get("hash") not in (None, inputs["encoder"]["hash"]):
            raise ContractError(f"--resume {out}: the dataset's encoder hash {inputs['encoder']['hash'][:12]}… "
                                f"differs from the run's {saved['encoder']['hash'][:12]}…")
    rtg_column = saved.get("rtg_column", "return_to_go") if resume else (overrides or {}).get("rtg_column")
    if rtg_column and rtg_column != "return_to_go":
        from ldt.relabel import load_rtg_column

        # the return tokens (and the default target) read this column instead of the data's own
        episodes.returns_to_go = load_rtg_column(episodes, rtg_column, where=str(dataset))
    if resume:
        config = config_cls(**{k: v for k, v in saved.items() if k in config_cls.__dataclass_fields__})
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
    if not config.encoder:
        raise ContractError(f"{dataset}: meta/ldt.json records no encoder; cannot pin the checkpoint to one")
    return run, episodes, inputs, config


def _setup(model_type: str, dataset: str, out: Path, preset: str, overrides: dict | None,
           policies: list[int] | None, target_return: float | None, resume: bool, compile: bool, precision: str,
           top_percent: float | None) -> _Training:
    """`_load_run`, then create the folder and build accelerator, model, optimizer; a resume restores its state."""
    from accelerate import Accelerator
    from accelerate.utils import ProjectConfiguration, set_seed

    from ldt import runs

    model_cls, config_cls, _ = model_classes(model_type)
    run, episodes, inputs, config = _load_run(model_type, config_cls, dataset, out, preset, overrides, policies,
                                              target_return, resume, top_percent)
    resume, state_dir = run.resumed, out / STATE_DIR
    run.create()
    if not resume:
        run.record_inputs(**inputs)
    accelerator = Accelerator(log_with="tensorboard",
                              project_config=ProjectConfiguration(project_dir=str(out), logging_dir=str(out / "logs")))
    if not resume:
        from ldt.precision import resolve_precision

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
        runs.load_training_state(accelerator, state_dir)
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
    batch = t.episodes.sample(sampler.rng, config.batch_size, config.context, as_torch=True)
    # a model's own augmentation draws from (seed, step): reproducible, and resumable with no extra state
    aug = torch.Generator().manual_seed(config.seed * 1_000_003 + sampler.step)
    batch = t.unwrapped.training_batch(batch, aug)
    return {k: v.to(t.accelerator.device, non_blocking=True) for k, v in batch.items()}


def _update(t: _Training, batch: dict) -> tuple[float, dict[str, float], torch.Tensor]:
    """One gradient step, counted in t.sampler.step; (loss, its named parts, grad norm before clipping).

    Raises NonFiniteLossError (after the step, before any save) where the loss is NaN or infinite.
    """
    from ldt.precision import autocast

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
              f"(mean-action predictor {t.baseline:.4f}), checkpoint {t.out}")


def _inputs(episodes) -> dict:
    """What the run reads, by content: recorded at the first run, compared on --resume (ldt.runs)."""
    from ldt.contracts import folder_hash

    data_hash = folder_hash(episodes.root, ("meta/info.json", "meta/episodes/*/*.parquet", "data/*/*.parquet"))
    encoder = dict(episodes.meta.get("encoder") or {})
    return {"dataset": {"repo_id": str(episodes.repo_id), "revision": episodes.revision, "hash": data_hash},
            "encoder": {"repo_id": str(encoder.get("repo_id")), "hash": str(encoder.get("hash"))}}


def _save(accelerator, model, config, out: Path, state_dir: Path, sampler, episodes, baseline: float) -> None:
    """Training state, then weights + card, each written to a temporary sibling and renamed into place.

    accelerate's save_state writes files one by one into its folder, so a kill there would leave a
    truncated optimizer.bin: it saves into a staging folder (one name for every rank) that is swapped in.
    """
    from ldt import runs
    from ldt.diskfull import guard

    staging = runs.staging_path(state_dir)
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
        runs.swap_in(staging, state_dir)
    with runs.atomic_files(out) as tmp:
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
    hyper += {"dt": ["return_scale", "target_return", "rtg_column"], "bc": ["tokens"], "bc-mlp": ["stack"],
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


__all__ = ["train", "build_config", "select_target", "model_classes", "MODEL_TYPES", "add_arguments", "run"]
