"""`ldt train iql|cql|td3bc|d3rlpy-dt|mopo`: d3rlpy's offline-RL algorithms on a latent dataset, into an ldt checkpoint
(mopo: d3rlpy's SAC also on its own penalised rollouts in a world model, ldt.training.mopo).

The loop is ldt's, the updates are d3rlpy's (`algo.update(batch)` on `MDPDataset` mini-batches), so the run
is bounded by steps, seeded (`d3rlpy.seed`: numpy, torch, python), and resumable from its last save
(`model.d3` holds the networks, the target networks, the optimisers and their schedules; the RNG states and
the step are saved beside it). The checkpoint folder:

| file | what |
|---|---|
| `config.json` | PeerConfig: model type, hyperparameters, dataset id + revision, encoder id + hash, transform, latent normalisation, reward scale, train seeds, d3rlpy version, sha256 of `model.d3` |
| `model.d3` | d3rlpy's own saved learnable (`d3rlpy.load_learnable("model.d3")` works without ldt); `--resume` reads it |
| `model.safetensors` | the networks' weights: what `ldt eval` loads (into the algorithm rebuilt from config.json) |
| `README.md` | model card; `learning_curve.png` the losses; `training_state/` what `--resume` needs |
"""

from __future__ import annotations

import math
import pickle
import random
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from ldt.core.filenames import STATE_DIR
from ldt.data.contracts import ContractError, sha256_file
from ldt.core.errors import ConfigError, NonFiniteLossError, UsageError
from ldt.models.peers.data import mdp_columns
from ldt.models.peers.configuration_peers import MOPO_FIELDS, PEER_TYPES, Q_LEARNING, PeerConfig, preset_values
from ldt.models.peers.modeling_peers import WEIGHTS, load_algo, make_algo, read_config, write_config
from ldt.training.base import check_resume_length, latent_inputs, pin_inputs
from ldt.core.runs import claim
from ldt.training.snapshots import clip_snapshots, snapshot_steps, take_snapshot
from ldt.core.thirdparty import quiet_d3rlpy

CURVE_PNG = "learning_curve.png"
# `ldt train` flags a peer understands (others, e.g. --window, are refused by name)
_FIELDS = set(PeerConfig.__dataclass_fields__) | {"epochs"}


def build_config(model_type: str, episodes, preset: str = "paper", overrides: dict | None = None,
                 target_return: float | None = None, top_percent: float | None = None) -> PeerConfig:
    """Type defaults <- preset <- overrides, plus provenance and normalisation from the dataset."""
    if model_type not in PEER_TYPES:
        raise ContractError(f"unknown peer type {model_type!r}; choose from {', '.join(PEER_TYPES)}")
    values = {**preset_values(model_type, preset), **(overrides or {})}
    unknown = set(values) - _FIELDS
    if unknown:
        raise ConfigError(f"unknown {model_type} config field(s): {sorted(unknown)}")
    epochs = values.pop("epochs", None)
    returns = episodes.episode_returns().astype(np.float64)
    if values.get("reward_scale") is None:
        spread = float(returns.max() - returns.min())
        # IQL's D4RL convention (returns spanning ~1000) for Q-learning; ldt's DT return scale for the DT
        values["reward_scale"] = (1000.0 / spread if spread > 1e-6 else 1.0) if model_type in Q_LEARNING else 1e-3
    values.setdefault("context", 1 if model_type in Q_LEARNING else 20)
    config = PeerConfig(model_type=model_type, **values)
    if epochs is not None:  # a length in passes over the frames: every method can be given the same
        config = replace(config, steps=max(1, math.ceil(float(epochs) * episodes.num_frames / config.batch_size)))
    mean, std = episodes.state_stats()
    meta = episodes.meta
    dataset = {**episodes.record(), "episodes": episodes.num_episodes}
    if top_percent is not None:
        dataset["top_percent"] = float(top_percent)
    d3rlpy = quiet_d3rlpy()
    return replace(
        config, state_dim=episodes.latent_dim, dataset=dataset, encoder=dict(meta.get("encoder", {})),
        transform=dict(meta.get("transform", {})),
        target_return=float(target_return if target_return is not None else returns.max()),
        train_seeds=list(episodes.all_seeds), state_mean=mean.astype(float).tolist(),
        state_std=std.astype(float).tolist(), d3rlpy_version=d3rlpy.__version__,
    )


def _rng_state() -> dict:
    return {"numpy": np.random.get_state(), "torch": torch.get_rng_state(), "python": random.getstate()}


def _set_rng_state(state: dict) -> None:
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])


def _resumable(out: Path) -> bool:
    return (out / STATE_DIR / "state.pkl").is_file() and (out / WEIGHTS).is_file()


def train(model_type: str, dataset: str, out: str | Path, preset: str = "paper", overrides: dict | None = None,
          policies: list[int] | None = None, target_return: float | None = None, resume: bool = False,
          progress: bool = True, top_percent: float | None = None, world_model: str | None = None,
          **_ignored) -> Path:
    """Train a d3rlpy peer and write the checkpoint folder `out`; returns it (`world_model`: mopo's, an id or folder)."""
    out = Path(out)
    overrides = dict(overrides or {})
    world_model = overrides.pop("world_model", world_model)  # (`ldt train`'s flags arrive as overrides)
    if world_model is not None and model_type != "mopo":
        raise UsageError(f"--world-model: only mopo rolls its policy out in a world model, not {model_type}")
    if world_model is None and model_type == "mopo" and not resume:
        raise UsageError("mopo needs --world-model (an `ldt train-world-model` checkpoint of these latents)")
    run = claim(out, f"train {model_type}", resume, resumable=_resumable)
    with run.guard():
        config, episodes = _settle(model_type, dataset, out, run.resumed, preset, overrides, policies,
                                   target_return, top_percent)
        config, rollouts, dreamer = _world(config, episodes, world_model)
        inputs = latent_inputs(episodes)
        if dreamer is not None:
            inputs["world_model"] = dreamer
        pin_inputs(run, inputs)  # a resume on other data, encoder or world model is refused here
        data = mdp_columns(episodes).to_mdp_dataset(stack=1 if model_type == "d3rlpy-dt" else config.context)
        quiet_d3rlpy().seed(config.seed)
        algo, step, history = _start(out, config, data, run.resumed)
        if run.resumed:
            check_resume_length(out, step, (overrides or {}).get("steps"))
            if rollouts is not None:
                rollouts.load(out / STATE_DIR, step)
        step = _loop(out, run, algo, config, data, episodes, step, history, progress, rollouts)
        if not (out / "config.json").exists():  # a resumed run that was already at its last step
            _save(out, algo, config, step, history, episodes, rollouts)
    if progress:
        last = history[-1][1] if history else {}
        print(f"ldt train {model_type}: {step} steps, final losses "
              f"{', '.join(f'{k} {v:.4g}' for k, v in last.items())}, checkpoint {out}")
    return out


def _settle(model_type, dataset, out: Path, resumed: bool, preset, overrides, policies, target_return, top_percent):
    """The run's config (a resumed run's own, its length alone changeable) and the episodes it trains on."""
    from ldt.data.windows import LatentEpisodes

    if resumed:
        config = read_config(out)
        if config.model_type != model_type:
            raise ContractError(f"{out}: holds a {config.model_type!r} run, not {model_type!r}")
        if overrides and "steps" in overrides:  # only the length of the run may change on resume
            config = replace(config, steps=int(overrides["steps"]))
        policies, top_percent = config.policies, config.dataset.get("top_percent")
    episodes = LatentEpisodes.load(dataset, policies=policies, top_percent=top_percent)
    if not resumed:
        config = replace(build_config(model_type, episodes, preset, overrides, target_return, top_percent),
                         policies=policies)
    if not config.encoder:
        raise ContractError(f"{dataset}: meta/ldt.json records no encoder; cannot pin the checkpoint to one")
    if config.state_dim != episodes.latent_dim:
        raise ContractError(f"{dataset}: latent dim {episodes.latent_dim} != the run's {config.state_dim}")
    return config, episodes


def _world(config: PeerConfig, episodes, spec: str | None):
    """(config, mopo's rollouts, the record of the world model they dream in: `spec`, or a resumed run's recorded
    one); (config, None, None) for the other peers."""
    if config.model_type != "mopo":
        return config, None, None
    from ldt.training.mopo import ModelRollouts, world_model_input

    if spec is None:  # resumed: the record's id (a Hub id at its commit, or the folder's absolute path)
        rec = config.world_model
        spec = rec["repo_id"] if rec.get("local") or not rec.get("revision") else f"{rec['repo_id']}@{rec['revision']}"
    wm, record = world_model_input(spec)
    if not config.world_model:  # a fresh run; a resumed one keeps its record (pin_inputs checks the content)
        config = replace(config, world_model=record)
    return config, ModelRollouts(config, wm, episodes), record


def _start(out: Path, config: PeerConfig, data, resumed: bool):
    """(algorithm, step, loss history): a fresh one fitted to the data, or the saved one and its RNG state."""
    from d3rlpy.algos.utility import build_scalers_with_trajectory_slicer, build_scalers_with_transition_picker

    if resumed:
        if sha256_file(out / WEIGHTS) != config.weights_sha256:
            raise ContractError(f"{out / WEIGHTS}: content differs from the sha256 config.json records")
        algo = load_algo(out / WEIGHTS)
        with open(out / STATE_DIR / "state.pkl", "rb") as f:
            state = pickle.load(f)
        step, history = int(state["step"]), [tuple(h) for h in state["history"]]
        _set_rng_state(state["rng"])
    else:
        algo = make_algo(config)
        is_dt = config.model_type == "d3rlpy-dt"
        (build_scalers_with_trajectory_slicer if is_dt else build_scalers_with_transition_picker)(algo, data)
        algo.create_impl((config.obs_dim,), 3)
        step, history = 0, []
    algo._grad_step = step  # TD3+BC's delayed actor updates and the DT's warm-up count from it
    return algo, step, history


def _loop(out: Path, run, algo, config: PeerConfig, data, episodes, step: int, history: list, progress: bool,
          rollouts=None) -> int:
    """d3rlpy updates up to `config.steps`: the loss curve, resumable saves and the log-spaced snapshots; mopo's
    model rollouts every `rollout_every` updates, and its batches mixed from real and dreamt transitions."""
    from ldt.core.progress import progress_bar

    snaps = set(snapshot_steps(config.steps, clip_snapshots(config.steps, config.snapshots)))
    if step in snaps:  # a kill between the save and its copy
        take_snapshot(out, step)
    bar = progress_bar(total=config.steps, initial=step, desc=f"train {config.model_type}", unit="step",
               disable=not progress, dynamic_ncols=True, mininterval=2.0)
    running: dict[str, list[float]] = {}
    t0, n0 = time.perf_counter(), step
    while step < config.steps:
        if rollouts is not None and rollouts.due(step):
            for k, v in rollouts.roll(algo).items():
                running.setdefault(k, []).append(v)
        if config.model_type == "d3rlpy-dt":
            batch = data.sample_trajectory_batch(config.batch_size, length=config.context)
        else:
            batch = (data.sample_transition_batch(config.batch_size) if rollouts is None
                     else rollouts.batch(data, config.batch_size))
        step += 1
        for k, v in algo.update(batch).items():
            running.setdefault(k, []).append(float(v))
        if step % config.log_every == 0 or step == config.steps:
            point = {k: float(np.mean(v)) for k, v in running.items()}
            if not all(math.isfinite(v) for v in point.values()):
                raise NonFiniteLossError(step)
            history.append((step, point))
            rate = (step - n0) / max(time.perf_counter() - t0, 1e-9)
            bar.set_postfix({k: f"{v:.3g}" for k, v in list(point.items())[:3]} | {"steps/s": f"{rate:.1f}"})
            running = {}
        bar.update(1)
        if step % config.save_every == 0 or step == config.steps or step in snaps:
            _save(out, algo, config, step, history, episodes, rollouts)
            run.mark_saved()
            if step in snaps:
                take_snapshot(out, step)
    bar.close()
    return step


def _save(out: Path, algo, config: PeerConfig, step: int, history, episodes, rollouts=None) -> None:
    """model.d3, the RNG state (and mopo's model buffer) and config.json, each atomically; config.json last (it
    pins model.d3's hash)."""
    from ldt.core.atomic import atomic_write

    from ldt.models.peers.modeling_peers import SAFETENSORS, PeerModel

    atomic_write(out / WEIGHTS, lambda p: algo.save(str(p)))
    atomic_write(out / SAFETENSORS, lambda p: PeerModel(config, algo).save_networks(Path(p)))
    (out / STATE_DIR).mkdir(exist_ok=True)
    if rollouts is not None:
        rollouts.save(out / STATE_DIR, step)
    state = {"step": step, "history": history, "rng": _rng_state()}
    atomic_write(out / STATE_DIR / "state.pkl", lambda p: Path(p).write_bytes(pickle.dumps(state)))
    config = replace(config, weights_sha256=sha256_file(out / WEIGHTS))
    write_config(out, config)
    write_card(out, config, episodes, history)
    plot_curve(out / CURVE_PNG, history, config.model_type)


def plot_curve(path: Path, history, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    # every key any point has: mopo's dream_reward / dream_penalty are in the points whose window held a rollout
    for key in dict.fromkeys(k for _, point in history for k in point):
        xs, ys = zip(*[(s, point[key]) for s, point in history if key in point])
        ax.plot(xs, ys, label=key)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (mopo: and per-step dream reward, penalty)")
    ax.set_yscale("symlog")
    ax.set_title(f"ldt train {title} (d3rlpy)")
    if history:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


_KIND = {"iql": "Implicit Q-Learning (Kostrikov et al. 2022)", "cql": "Conservative Q-Learning (Kumar et al. 2020)",
         "td3bc": "TD3+BC (Fujimoto & Gu 2021)", "d3rlpy-dt": "Decision Transformer (d3rlpy's implementation)",
         "mopo": "MOPO (Yu et al. 2020), an actor-critic that also learns in a world model's dream,"}


def write_card(out: Path, config: PeerConfig, episodes, history) -> None:
    from ldt.cards import save_model_card

    repo_id = config.dataset.get("repo_id", "")
    hyper = ["model_type", "context", "hidden_size", "n_layer", "steps", "batch_size", "lr", "gamma", "tau",
             "reward_scale", "seed"]
    hyper += {"iql": ["expectile", "weight_temp"], "cql": ["conservative_weight"], "td3bc": ["alpha"],
              "d3rlpy-dt": ["n_head", "dropout", "warmup_steps", "grad_clip", "weight_decay", "target_return"],
              "mopo": [*MOPO_FIELDS, "world_model"]}[
        config.model_type]

    def shown(k):
        v = getattr(config, k)
        return f"`{v.get('repo_id')}` (hash `{str(v.get('hash'))[:12]}…`)" if k == "world_model" else v

    rows = "\n".join(f"| {k} | {shown(k)} |" for k in hyper)
    final = ", ".join(f"{k} {v:.4g}" for k, v in history[-1][1].items()) if history else "n/a"
    subset = f", the top {config.dataset['top_percent']:g}% of episodes by return" if "top_percent" in config.dataset else ""
    text = f"""---
library_name: d3rlpy
---

# ldt {config.model_type}: {_KIND[config.model_type]} in a VAE-GAN's latent space (CarRacing-v3)

Trained with `ldt train {config.model_type}` (d3rlpy {config.d3rlpy_version}) on the latent dataset `{repo_id}`
(revision `{config.dataset.get('revision')}`): {episodes.num_episodes} episodes, {episodes.num_frames} frames,
behaviour policies {config.policies if config.policies is not None else 'all'}{subset}.
It expects observations encoded by the encoder `{config.encoder.get('repo_id')}` (hash
`{config.encoder.get('hash')}`) after the transform `{config.transform}`; the latent normalisation
(`state_mean`, `state_std`) is in `config.json` and inside `{WEIGHTS}` (d3rlpy's observation scaler).

| hyperparameter | value |
|---|---|
{rows}

Final losses: {final}; curves in `{CURVE_PNG}`. `d3rlpy.load_learnable("{WEIGHTS}")` loads the algorithm alone.

## Evaluation

`ldt eval --policy <this checkpoint> --episodes 20` (env seeds disjoint from the {len(config.train_seeds)}
training seeds recorded in `config.json`).
"""
    save_model_card(out, text, asdict(config))  # ldt.cards fills the Hub fields, as for every checkpoint


def checkpoint_summary(out: Path) -> dict:
    """What a benchmark records of a trained peer: type, steps, final losses (from the saved state)."""
    with open(Path(out) / STATE_DIR / "state.pkl", "rb") as f:
        state = pickle.load(f)
    return {"model_type": read_config(out).model_type, "steps": state["step"],
            "final_losses": state["history"][-1][1] if state["history"] else {}}


__all__ = ["train", "build_config", "checkpoint_summary", "STATE_DIR"]
