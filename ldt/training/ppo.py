"""Training of `ldt train-policy`: SB3 PPO / RecurrentPPO built from a config, run, checkpointed and evaluated.

`train` reads as setup (a fresh run or the resumed one) -> SB3's `learn` loop (callbacks log episodes and save
checkpoints) -> finish (save, learning curve, evaluation through `ldt.cli.eval`, config.json and card).
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, replace
from pathlib import Path

from ldt.core.thirdparty import quiet_gym

quiet_gym()  # before stable-baselines3 imports old gym and it prints its banner

from ldt.env.factory import DEFAULT_RENDERER, Renderer, renderer_of_meta
from ldt.core.errors import ContractError, OutputFolderError, UsageError
from ldt.models.ppo.card import plot_learning_curve, write_card
from ldt.models.ppo.config import (ALGOS, CKPT_DIR, CKPT_RE, EPISODES_CSV, MODEL_FILE, VECNORM_FILE, preset_config,
                            TrainPolicyConfig, read_config, write_config)
from ldt.models.ppo.envs import make_training_env
from ldt.evaluation.loop import EvalConfig, evaluate as run_eval
from ldt.training.base import check_resume_length
from ldt.core.runs import claim

EVAL_SEED = 10_000  # base of the final evaluation's seeds (drawn by ldt.cli.eval)


def activation(name: str):
    import torch.nn as nn

    table = {"gelu": nn.GELU, "tanh": nn.Tanh, "relu": nn.ReLU}
    if name not in table:
        raise ContractError(f"unknown activation_fn {name!r}; choose from {sorted(table)}")
    return table[name]


def algo_class(algo: str):
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "ppo-lstm":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    raise UsageError(f"unknown algorithm {algo!r}; choose from {', '.join(ALGOS)}")


def build_model(algo: str, preset: str | TrainPolicyConfig, env, tensorboard_log: str | None = None,
                verbose: int = 0):
    """The SB3 model for `algo` with a preset's (or a config's) hyperparameters; no training."""
    cfg = preset_config(preset) if isinstance(preset, str) else preset
    policy_kwargs = dict(log_std_init=cfg.log_std_init, ortho_init=cfg.ortho_init,
                         activation_fn=activation(cfg.activation_fn))
    if algo == "ppo-lstm":
        policy_kwargs.update(enable_critic_lstm=cfg.enable_critic_lstm, lstm_hidden_size=cfg.lstm_hidden_size)
    policy = "CnnLstmPolicy" if algo == "ppo-lstm" else "CnnPolicy"
    return algo_class(algo)(
        policy, env, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm, learning_rate=cfg.learning_rate, use_sde=cfg.use_sde,
        sde_sample_freq=cfg.sde_sample_freq, policy_kwargs=policy_kwargs, tensorboard_log=tensorboard_log,
        seed=cfg.seed, verbose=verbose, device="auto")


def latest_checkpoint(out: Path) -> tuple[int, Path] | None:
    """(timesteps, zip) of the newest checkpoint in out/checkpoints, or None."""
    found = [(int(m.group(1)), p) for p in (out / CKPT_DIR).glob("model_*_steps.zip")
             if (m := CKPT_RE.search(p.name))]
    return max(found) if found else None


def _episode_log_class():
    """SB3's BaseCallback is imported with SB3 (not at `ldt --help`): the class is made on first use."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeLog(BaseCallback):
        """Appends (timesteps, env_steps, return, length) of each finished episode, from Monitor's info;
        shows progress, and stops the run cleanly past `time_limit_min` (the final save and eval still happen)."""

        def __init__(self, out: Path, cfg: TrainPolicyConfig, total: int):
            super().__init__()
            self.out, self.cfg, self.total = out, cfg, total

        def _on_training_start(self) -> None:
            from ldt.core.progress import progress_bar

            self.file = open(self.out / EPISODES_CSV, "a", newline="")
            self.writer = csv.writer(self.file)
            self.bar = progress_bar(total=self.total, initial=self.num_timesteps, unit="step", desc="train-policy",
                            mininterval=5)
            self.t0, self.n0 = time.time(), self.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    ep = info["episode"]
                    self.writer.writerow([self.num_timesteps, self.num_timesteps * self.cfg.action_repeat,
                                          round(float(ep["r"]), 3), int(ep["l"])])
                    self.file.flush()
            self.bar.update(self.num_timesteps - self.bar.n)
            limit = self.cfg.time_limit_min
            return limit is None or time.time() - self.t0 < 60 * limit

        def _on_training_end(self) -> None:
            self.file.close()
            self.bar.close()
            self.seconds = time.time() - self.t0
            self.steps_per_s = (self.num_timesteps - self.n0) / max(self.seconds, 1e-9)

    return EpisodeLog


def _callbacks(out: Path, cfg: TrainPolicyConfig, total: int):
    from stable_baselines3.common.callbacks import CheckpointCallback

    # CheckpointCallback counts calls, one per vectorised step (= n_envs timesteps)
    ckpt = CheckpointCallback(save_freq=max(cfg.save_every // cfg.n_envs, 1), save_path=str(out / CKPT_DIR),
                              name_prefix="model", save_vecnormalize=True)
    return _episode_log_class()(out, cfg, total), ckpt


def _trim_episode_log(out: Path, upto: int) -> None:
    """On resume, drop episodes logged after the checkpoint we go back to (they will be re-run)."""
    path = out / EPISODES_CSV
    if not path.exists():
        return
    rows = [r for r in csv.reader(path.open()) if r and (r[0] == "timesteps" or int(r[0]) <= upto)]
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def evaluate(out: str | Path, episodes: int, seed: int = EVAL_SEED, renderer: Renderer = DEFAULT_RENDERER,
             max_steps: int | None = None) -> dict:
    """The saved policy through `ldt.cli.eval` (the raw env, as `ldt collect` / `ldt eval` drive it)."""

    config = read_config(Path(out))
    # one env at a time: an SB3 policy is not batched, so lockstep envs would only interleave its episodes
    res = run_eval(EvalConfig(policy=f"{config['algo']}:{out}", episodes=episodes, seed=seed, renderer=renderer,
                              max_steps=max_steps, envs_per_worker=1))
    return {**res, "returns": [round(r, 2) for r in res["returns"]]}


@dataclass
class _Run:
    """What setup hands the loop and finish: the run's settings and where it is."""

    out: Path
    algo: str
    preset: str
    cfg: TrainPolicyConfig
    renderer: Renderer
    resume_from: tuple[int, Path] | None = None


def _setup(algo: str, out: Path, preset: str, cfg: TrainPolicyConfig | None, resume: bool, renderer: Renderer,
           timesteps: int | None, time_limit_min: float | None) -> _Run:
    """A fresh run (refusing a folder that holds one) or the resumed run's saved settings."""
    algo_class(algo)  # an unknown algorithm is refused before anything is written

    # --out is owned (ldt.core.runs): a folder train-policy did not make (a DT checkpoint, a dataset) is refused
    has_state = lambda d: latest_checkpoint(d) is not None or (d / MODEL_FILE).exists()  # noqa: E731
    resume = claim(out, "train-policy", resume, resumable=has_state, legacy=has_state).resumed
    if resume:
        old = read_config(out)
        if old["algo"] != algo:
            raise OutputFolderError(f"{out}: holds a {old['algo']} run; cannot resume it as {algo}")
        saved = TrainPolicyConfig(**old["hyperparameters"])
        # a resumed run keeps its hyperparameters; only the target length may change
        cfg = replace(saved, timesteps=timesteps or saved.timesteps, time_limit_min=time_limit_min)
        found = latest_checkpoint(out)
        if found is None:
            raise ContractError(f"{out / CKPT_DIR}: no checkpoint (model_*_steps.zip) to resume from")
        check_resume_length(out, found[0], timesteps, "timesteps", "--timesteps")
        # the run keeps the renderer it was trained with (was: a non-exact one resumed as stock)
        return _Run(out, algo, old["preset"], cfg, renderer_of_meta(old, str(out / "config.json")), found)
    cfg = replace(cfg or preset_config(preset), **({"timesteps": timesteps} if timesteps else {}),
                  **({"time_limit_min": time_limit_min} if time_limit_min else {}))
    if (out / MODEL_FILE).exists() or latest_checkpoint(out) is not None:
        raise OutputFolderError(f"{out}: already holds a run; use --resume to continue it or pick a new --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / EPISODES_CSV).write_text("timesteps,env_steps,return,length\n")
    return _Run(out, algo, preset, cfg, Renderer.parse(renderer))


def _load_or_build(run: _Run, env, verbose: int):
    """The resumed checkpoint (with its normalisation statistics), or a new model."""
    tb = str(run.out / "tensorboard")
    if run.resume_from is None:
        return build_model(run.algo, run.cfg, env, tensorboard_log=tb, verbose=verbose), env
    steps, zip_path = run.resume_from
    vecnorm = run.out / CKPT_DIR / f"model_vecnormalize_{steps}_steps.pkl"
    if env.__class__.__name__ == "VecNormalize":
        if not vecnorm.exists():
            raise ContractError(f"{vecnorm}: normalisation statistics missing for checkpoint {zip_path.name}")
        from stable_baselines3.common.vec_env import VecNormalize

        env = VecNormalize.load(str(vecnorm), env.venv)
    try:
        model = algo_class(run.algo).load(str(zip_path), env=env, tensorboard_log=tb, device="auto")
    except Exception as err:  # SB3 raises zipfile/pickle/torch errors on a damaged file
        raise ContractError(f"{zip_path}: cannot load checkpoint ({type(err).__name__}: {err})") from None
    _trim_episode_log(run.out, model.num_timesteps)
    return model, env


def _finish(run: _Run, model, env, episode_log) -> dict:
    """Save (the final state is the published model and the newest checkpoint), plot, evaluate, write the card."""
    out = run.out
    model.save(out / MODEL_FILE)
    model.save(out / CKPT_DIR / f"model_{model.num_timesteps}_steps.zip")
    vec = model.get_vec_normalize_env()
    if vec is not None:
        vec.save(str(out / VECNORM_FILE))
        vec.save(str(out / CKPT_DIR / f"model_vecnormalize_{model.num_timesteps}_steps.pkl"))
    env.close()
    plot_learning_curve(out, title=f"{run.algo} ({run.preset}) on {run.renderer.env_id}")
    extra = {"status": "done", "num_timesteps": int(model.num_timesteps),
             "steps_per_s": getattr(episode_log, "steps_per_s", None),
             "train_seconds": getattr(episode_log, "seconds", None)}
    write_config(out, run.algo, run.preset, run.cfg, run.renderer, **extra)  # SB3Policy.load reads it for the eval
    if run.cfg.eval_episodes > 0:
        extra["eval"] = evaluate(out, run.cfg.eval_episodes, renderer=run.renderer, max_steps=run.cfg.eval_max_steps)
    config = write_config(out, run.algo, run.preset, run.cfg, run.renderer, **extra)
    write_card(out, config)
    return config


def train(algo: str, out: str | Path, preset: str = "cpu", cfg: TrainPolicyConfig | None = None,
          resume: bool = False, renderer: Renderer | str = DEFAULT_RENDERER, subproc: bool = False, verbose: int = 0,
          timesteps: int | None = None, time_limit_min: float | None = None) -> dict:
    """Train (or resume) a policy into `out`; returns the final config.json contents.

    On resume the run's saved hyperparameters are used; `timesteps` (the new total) and
    `time_limit_min` are the only overrides.
    """
    run = _setup(algo, Path(out), preset, cfg, resume, renderer, timesteps, time_limit_min)
    write_config(run.out, algo, run.preset, run.cfg, run.renderer, status="training")
    if run.cfg.torch_threads:
        import torch

        torch.set_num_threads(run.cfg.torch_threads)
    env = make_training_env(run.cfg, renderer=run.renderer, monitor_dir=run.out / "monitor", resume=resume,
                            subproc=subproc)
    model, env = _load_or_build(run, env, verbose)
    episode_log, ckpt = _callbacks(run.out, run.cfg, run.cfg.timesteps)
    remaining = run.cfg.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=[episode_log, ckpt], tb_log_name=algo, reset_num_timesteps=not resume,
                    progress_bar=False)
    return _finish(run, model, env, episode_log)
