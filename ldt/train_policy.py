"""`ldt train-policy ppo|ppo-lstm`: the paper's online behaviour policies, trained with SB3 (Table 1)."""

from __future__ import annotations

import csv
import json
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import gymnasium as gym
import numpy as np

from ldt.env import ObsTransform, TransformObservation, env_id, make_env

ALGOS = ("ppo", "ppo-lstm")
MODEL_FILE = "model.zip"  # SB3's own format: weights, optimiser state, timestep counter
VECNORM_FILE = "vecnormalize.pkl"  # only when a preset normalises rewards/observations
CKPT_DIR = "checkpoints"
EPISODES_CSV = "episodes.csv"  # timesteps, return, length of every finished training episode
CURVE_PNG = "learning_curve.png"
CKPT_RE = re.compile(r"model_(\d+)_steps\.zip$")


@dataclass
class TrainPolicyConfig:
    """Every knob of a training run. Defaults are the paper's Table 1 (the `paper` preset)."""

    n_envs: int = 8
    n_steps: int = 512
    batch_size: int = 128
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    learning_rate: float = 1e-4
    use_sde: bool = True
    sde_sample_freq: int = 4
    log_std_init: float = -2.0
    ortho_init: bool = False
    activation_fn: str = "gelu"
    lstm_hidden_size: int = 128  # ppo-lstm only
    enable_critic_lstm: bool = False  # ppo-lstm only
    frame_stack: int = 2
    action_repeat: int = 1  # env frames per policy decision (1 = the paper's setting)
    episode_steps: int | None = None  # training-episode limit in env frames; None = CarRacing's 1000
    norm_obs: bool = False
    norm_reward: bool = False
    transform: dict = field(default_factory=lambda: ObsTransform().to_dict())
    timesteps: int = 4_000_000  # SB3 timesteps = policy decisions summed over envs
    save_every: int = 100_000  # checkpoint period in timesteps
    eval_episodes: int = 5
    eval_max_steps: int | None = None  # None = the env's own 1000-step limit
    time_limit_min: float | None = None  # stop (and save) after this many minutes of training
    seed: int = 0
    torch_threads: int | None = None  # None = torch's default (all cores)


PRESETS: dict[str, TrainPolicyConfig] = {
    "paper": TrainPolicyConfig(),
    # `quick`: what learned fastest within ~25 min on 2 shared CPU cores. Compared with `paper`:
    # - action_repeat 2 (RL Zoo's CarRacing FrameSkip, the source of Table 1's numbers): half the
    #   policy/optimiser cost per env frame, and credit assignment over half as many decisions;
    # - 4 envs x 128 steps = 512-sample rollouts (paper: 4096), so the policy updates ~8x as often
    #   in the first minutes; 4 epochs instead of 10 (the optimiser, not the env, dominated on CPU);
    # - lr 3e-4 (SB3's default) instead of 1e-4, since the run is short;
    # - reward normalisation (RL Zoo's CarRacing setting): stabilises the value loss early on;
    #   its running statistics travel with the checkpoint (vecnormalize.pkl) and on --resume;
    # - one torch thread: on 2 cores shared with the env loop (and other jobs) a second OpenMP thread
    #   made each minibatch 4x slower (0.82 s vs 3.25 s measured under load).
    "quick": TrainPolicyConfig(n_envs=4, n_steps=128, batch_size=128, n_epochs=4, learning_rate=3e-4,
                               action_repeat=2, norm_reward=True, timesteps=40_000, save_every=10_000,
                               eval_episodes=10, torch_threads=1),
}


def activation(name: str):
    import torch.nn as nn

    table = {"gelu": nn.GELU, "tanh": nn.Tanh, "relu": nn.ReLU}
    if name not in table:
        raise ValueError(f"unknown activation_fn {name!r}; choose from {sorted(table)}")
    return table[name]


class ActionRepeat(gym.Wrapper):
    """Repeat each action `k` env frames, summing rewards; returns the last frame (RL Zoo FrameSkip)."""

    def __init__(self, env: gym.Env, k: int):
        super().__init__(env)
        self.k = k

    def step(self, action):
        total = 0.0
        for _ in range(self.k):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


def make_training_env(cfg: TrainPolicyConfig, fast: bool = True, monitor_dir: str | Path | None = None,
                      resume: bool = False, subproc: bool = False):
    """raw CarRacing -> Monitor (true returns) -> ActionRepeat -> ObsTransform -> VecFrameStack [-> VecNormalize].

    VecNormalize is created fresh here; `--resume` replaces its statistics with the checkpoint's.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack, VecNormalize

    transform = ObsTransform.from_dict(cfg.transform)

    def wrap(env: gym.Env) -> gym.Env:
        if cfg.action_repeat > 1:
            env = ActionRepeat(env, cfg.action_repeat)
        return TransformObservation(env, transform)

    venv = make_vec_env(lambda: make_env(fast=fast, max_episode_steps=cfg.episode_steps), n_envs=cfg.n_envs, seed=cfg.seed,
                        monitor_dir=None if monitor_dir is None else str(monitor_dir),
                        monitor_kwargs={"override_existing": not resume}, wrapper_class=wrap,
                        vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv)
    venv = VecFrameStack(venv, n_stack=cfg.frame_stack)  # (n_envs, 64, 64, 2): last axis stacks frames
    if cfg.norm_obs or cfg.norm_reward:
        venv = VecNormalize(venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward, gamma=cfg.gamma)
    return venv


def algo_class(algo: str):
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "ppo-lstm":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    raise ValueError(f"unknown algorithm {algo!r}; choose from {', '.join(ALGOS)}")


def build_model(algo: str, preset: str | TrainPolicyConfig, env, tensorboard_log: str | None = None,
                verbose: int = 0):
    """The SB3 model for `algo` with a preset's (or a config's) hyperparameters; no training."""
    cfg = PRESETS[preset] if isinstance(preset, str) else preset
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


def _callbacks(out: Path, cfg: TrainPolicyConfig, total: int):
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
    from tqdm.auto import tqdm

    class EpisodeLog(BaseCallback):
        """Appends (timesteps, env_steps, return, length) of each finished episode, from Monitor's info."""

        def _on_training_start(self) -> None:
            self.file = open(out / EPISODES_CSV, "a", newline="")
            self.writer = csv.writer(self.file)
            self.bar = tqdm(total=total, initial=self.num_timesteps, unit="step", desc="train-policy",
                            mininterval=5)
            self.t0, self.n0 = time.time(), self.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    ep = info["episode"]
                    self.writer.writerow([self.num_timesteps, self.num_timesteps * cfg.action_repeat,
                                          round(float(ep["r"]), 3), int(ep["l"])])
                    self.file.flush()
            self.bar.update(self.num_timesteps - self.bar.n)
            # a bounded run: stop cleanly, the final save/eval below still happen
            return cfg.time_limit_min is None or time.time() - self.t0 < 60 * cfg.time_limit_min

        def _on_training_end(self) -> None:
            self.file.close()
            self.bar.close()
            self.seconds = time.time() - self.t0
            self.steps_per_s = (self.num_timesteps - self.n0) / max(self.seconds, 1e-9)

    # CheckpointCallback counts calls, one per vectorised step (= n_envs timesteps)
    ckpt = CheckpointCallback(save_freq=max(cfg.save_every // cfg.n_envs, 1), save_path=str(out / CKPT_DIR),
                              name_prefix="model", save_vecnormalize=True)
    return EpisodeLog(), ckpt


def _trim_episode_log(out: Path, upto: int) -> None:
    """On resume, drop episodes logged after the checkpoint we go back to (they will be re-run)."""
    path = out / EPISODES_CSV
    if not path.exists():
        return
    rows = [r for r in csv.reader(path.open()) if r and (r[0] == "timesteps" or int(r[0]) <= upto)]
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


def read_episodes(out: str | Path) -> np.ndarray:
    """(N, 4) float array: timesteps, env_steps, return, length of every logged training episode."""
    path = Path(out) / EPISODES_CSV
    rows = [r for r in csv.reader(path.open()) if r and r[0] != "timesteps"] if path.exists() else []
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def plot_learning_curve(out: str | Path, title: str = "", window: int = 10) -> Path:
    """learning_curve.png: per-episode returns and their running mean against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = read_episodes(out)
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(eps):
        x, r = eps[:, 1], eps[:, 2]
        ax.scatter(x, r, s=6, alpha=0.35, label="episode return")
        w = min(window, len(r))
        ax.plot(x[w - 1:], np.convolve(r, np.ones(w) / w, mode="valid"), color="C1",
                label=f"mean of last {w} episodes")
        ax.legend(loc="lower right")
    ax.set_xlabel("env steps (frames)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out) / CURVE_PNG
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_config(out: Path, algo: str, preset: str, cfg: TrainPolicyConfig, fast: bool, **extra) -> dict:
    config = {
        "model_type": algo,
        "algo": algo,
        "library": "stable-baselines3" if algo == "ppo" else "sb3-contrib",
        "sb3_class": "PPO" if algo == "ppo" else "RecurrentPPO",
        "policy": "CnnLstmPolicy" if algo == "ppo-lstm" else "CnnPolicy",
        "preset": preset,
        "env_id": env_id(fast),
        "transform": cfg.transform,
        "frame_stack": cfg.frame_stack,
        "action_repeat": cfg.action_repeat,
        "model_file": MODEL_FILE,
        "vecnormalize_file": VECNORM_FILE if (cfg.norm_obs or cfg.norm_reward) else None,
        "hyperparameters": asdict(cfg),
        **extra,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    return config


def read_config(out: Path) -> dict:
    path = out / "config.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no config.json (not an ldt train-policy folder)") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: corrupt config.json ({err})") from None


def evaluate(out: str | Path, episodes: int, seed: int = 10_000, fast: bool = True,
             max_steps: int | None = None) -> dict:
    """Roll the saved policy through the raw env, as `ldt collect/eval` do, over seeds seed..seed+episodes-1."""
    from tqdm.auto import tqdm

    from ldt.policies.sb3_policy import SB3Policy

    config = read_config(Path(out))
    policy = SB3Policy.load(config["algo"], str(out))
    env = make_env(fast=fast, max_episode_steps=max_steps)
    returns, seeds = [], list(range(seed, seed + episodes))
    for s in tqdm(seeds, desc="eval", unit="episode"):
        obs, _ = env.reset(seed=s)
        policy.reset(env, s)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy.act(obs, env))
            policy.observe(float(reward))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return {"policy": f"{config['algo']}:{out}", "episodes": episodes, "seeds": seeds,
            "max_steps": max_steps, "returns": [round(r, 2) for r in returns],
            "mean": float(np.mean(returns)), "std": float(np.std(returns))}


def write_card(out: Path, config: dict) -> None:
    ev = config.get("eval")
    hp = config["hyperparameters"]
    lines = ["---", "library_name: " + config["library"], "tags:", "- reinforcement-learning",
             "- CarRacing-v3", "- ldt", f"- {config['algo']}"]
    if ev:
        lines += ["model-index:", f"- name: {config['algo']}-CarRacing-v3", "  results:",
                  "  - task: {type: reinforcement-learning, name: reinforcement-learning}",
                  "    dataset: {type: CarRacing-v3, name: CarRacing-v3}",
                  "    metrics:", "    - type: mean_reward",
                  f"      value: {ev['mean']:.2f} +/- {ev['std']:.2f}", "      name: mean_reward"]
    lines += ["---", "", f"# {config['sb3_class']} ({config['policy']}) on CarRacing-v3 — ldt behaviour policy", "",
              f"Trained with `ldt train-policy {config['algo']} --preset {config['preset']}` "
              f"for {config.get('num_timesteps', '?')} timesteps "
              f"({config.get('num_timesteps', 0) * config['action_repeat']} env frames) on `{config['env_id']}`.",
              f"Observations: {config['transform']['size']}x{config['transform']['size']} "
              f"{'grayscale' if config['transform']['grayscale'] else 'RGB'}, frame stack {config['frame_stack']}, "
              f"action repeat {config['action_repeat']}.", ""]
    if ev:
        lines += ["## Evaluation", "", "Stochastic actions (as used for data collection), raw env, "
                  f"seeds {ev['seeds'][0]}..{ev['seeds'][-1]}"
                  + (f", {ev['max_steps']}-step episodes" if ev.get("max_steps") else "") + ".", "",
                  "| episodes | mean return | std |", "|---|---|---|",
                  f"| {ev['episodes']} | {ev['mean']:.2f} | {ev['std']:.2f} |", ""]
    if config.get("steps_per_s"):
        lines += [f"Training throughput: {config['steps_per_s']:.1f} timesteps/s over "
                  f"{config.get('train_seconds') or 0:.0f} s (last session; CPU, wall clock).", ""]
    lines += ["## Hyperparameters", "", "| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in hp.items()]
    lines += ["", "## Use", "", "```", f"ldt collect --policy {config['algo']}:THIS_FOLDER --episodes 10 --out DATA",
              f"ldt eval --policy {config['algo']}:THIS_FOLDER --episodes 10", "```", "",
              f"![learning curve]({CURVE_PNG})", ""]
    (out / "README.md").write_text("\n".join(lines))


def train(algo: str, out: str | Path, preset: str = "quick", cfg: TrainPolicyConfig | None = None,
          resume: bool = False, fast: bool = True, subproc: bool = False, verbose: int = 0,
          timesteps: int | None = None, time_limit_min: float | None = None) -> dict:
    """Train (or resume) a policy into `out`; returns the final config.json contents.

    On resume the run's saved hyperparameters are used; `timesteps` (the new total) and
    `time_limit_min` are the only overrides.
    """
    out = Path(out)
    algo_cls = algo_class(algo)
    if resume:
        old = read_config(out)
        if old["algo"] != algo:
            raise ValueError(f"{out}: holds a {old['algo']} run; cannot resume it as {algo}")
        preset = old["preset"]
        saved = TrainPolicyConfig(**old["hyperparameters"])
        # a resumed run keeps its hyperparameters; only the target length may change
        cfg = replace(saved, timesteps=timesteps or saved.timesteps, time_limit_min=time_limit_min)
        fast = old["env_id"] == env_id(True)
        found = latest_checkpoint(out)
        if found is None:
            raise FileNotFoundError(f"{out / CKPT_DIR}: no checkpoint (model_*_steps.zip) to resume from")
    else:
        cfg = replace(cfg or PRESETS[preset], **({"timesteps": timesteps} if timesteps else {}),
                      **({"time_limit_min": time_limit_min} if time_limit_min else {}))
        if (out / MODEL_FILE).exists() or latest_checkpoint(out) is not None:
            raise FileExistsError(f"{out}: already holds a run; use --resume to continue it or pick a new --out")
        out.mkdir(parents=True, exist_ok=True)
        (out / EPISODES_CSV).write_text("timesteps,env_steps,return,length\n")
    write_config(out, algo, preset, cfg, fast, status="training")
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(cfg.torch_threads)

    env = make_training_env(cfg, fast=fast, monitor_dir=out / "monitor", resume=resume, subproc=subproc)
    tb = str(out / "tensorboard")
    if resume:
        steps, zip_path = found
        vecnorm = out / CKPT_DIR / f"model_vecnormalize_{steps}_steps.pkl"
        if env.__class__.__name__ == "VecNormalize":
            if not vecnorm.exists():
                raise FileNotFoundError(f"{vecnorm}: normalisation statistics missing for checkpoint {zip_path.name}")
            from stable_baselines3.common.vec_env import VecNormalize

            env = VecNormalize.load(str(vecnorm), env.venv)
        try:
            model = algo_cls.load(str(zip_path), env=env, tensorboard_log=tb, device="auto")
        except Exception as err:  # SB3 raises zipfile/pickle/torch errors on a damaged file
            raise ValueError(f"{zip_path}: cannot load checkpoint ({type(err).__name__}: {err})") from None
        _trim_episode_log(out, model.num_timesteps)
    else:
        model = build_model(algo, cfg, env, tensorboard_log=tb, verbose=verbose)

    remaining = cfg.timesteps - model.num_timesteps
    episode_log, ckpt = _callbacks(out, cfg, cfg.timesteps)
    if remaining > 0:
        model.learn(remaining, callback=[episode_log, ckpt], tb_log_name=algo, reset_num_timesteps=not resume,
                    progress_bar=False)
    steps_per_s = getattr(episode_log, "steps_per_s", None)
    seconds = getattr(episode_log, "seconds", None)

    # the final state is both the published model and the newest checkpoint (so --resume can extend it)
    model.save(out / MODEL_FILE)
    model.save(out / CKPT_DIR / f"model_{model.num_timesteps}_steps.zip")
    vec = model.get_vec_normalize_env()
    if vec is not None:
        vec.save(str(out / VECNORM_FILE))
        vec.save(str(out / CKPT_DIR / f"model_vecnormalize_{model.num_timesteps}_steps.pkl"))
    env.close()

    plot_learning_curve(out, title=f"{algo} ({preset}) on {env_id(fast)}")
    extra = {"status": "done", "num_timesteps": int(model.num_timesteps), "steps_per_s": steps_per_s,
             "train_seconds": seconds}
    write_config(out, algo, preset, cfg, fast, **extra)  # SB3Policy.load reads it for the eval below
    if cfg.eval_episodes > 0:
        extra["eval"] = evaluate(out, cfg.eval_episodes, fast=fast, max_steps=cfg.eval_max_steps)
    config = write_config(out, algo, preset, cfg, fast, **extra)
    write_card(out, config)
    return config


def add_arguments(parser) -> None:
    parser.add_argument("algo", choices=ALGOS, help="ppo (SB3 PPO, CnnPolicy) or ppo-lstm (RecurrentPPO, CnnLstmPolicy)")
    parser.add_argument("--out", required=True, help="output folder (a Hub model repo: model.zip, config.json, README.md)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                        help="paper = Table 1 exactly (4e6 steps, for a GPU); quick = short CPU run")
    parser.add_argument("--timesteps", type=int, help="total timesteps (policy decisions over all envs)")
    parser.add_argument("--n-envs", type=int, help="parallel envs (changes the rollout size)")
    parser.add_argument("--n-steps", type=int, help="rollout steps per env per update")
    parser.add_argument("--batch-size", type=int, help="minibatch size")
    parser.add_argument("--save-every", type=int, help="checkpoint period in timesteps")
    parser.add_argument("--eval-episodes", type=int, help="evaluation episodes at the end (0 = none)")
    parser.add_argument("--eval-max-steps", type=int, help="cut evaluation episodes at this many steps")
    parser.add_argument("--seed", type=int, help="training seed")
    parser.add_argument("--torch-threads", type=int, help="torch CPU threads (quick preset: 1)")
    parser.add_argument("--episode-steps", type=int, help="cut training episodes at this many env frames")
    parser.add_argument("--time-limit-min", type=float, help="stop training after this many minutes (then save, eval)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--stock-env", action="store_true", help="train on gymnasium's CarRacing-v3, not ldt's fast copy")
    parser.add_argument("--subproc", action="store_true", help="one process per env (SubprocVecEnv)")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="SB3's own training log")


def run(args) -> int:
    from ldt.cli import CliError

    overrides = {k: getattr(args, k) for k in ("timesteps", "n_envs", "n_steps", "batch_size", "save_every",
                                               "eval_episodes", "eval_max_steps", "seed", "time_limit_min",
                                               "episode_steps", "torch_threads")
                 if getattr(args, k) is not None}
    if args.resume and set(overrides) - {"timesteps", "time_limit_min"}:
        extra = sorted(set(overrides) - {"timesteps", "time_limit_min"})
        raise CliError(f"--resume keeps the run's settings; only --timesteps and --time-limit-min may be given "
                       f"(got {', '.join('--' + k.replace('_', '-') for k in extra)})")
    if args.resume:
        cfg = None  # the run's own config.json; train() applies the two allowed overrides
    else:
        cfg = replace(PRESETS[args.preset], **overrides)
    if cfg is not None and cfg.n_envs * cfg.n_steps % cfg.batch_size and not args.resume:
        print(f"note: rollout size {cfg.n_envs * cfg.n_steps} is not a multiple of batch size {cfg.batch_size}")
    try:
        config = train(args.algo, args.out, args.preset, cfg, resume=args.resume, fast=not args.stock_env,
                       subproc=args.subproc, verbose=args.verbose, timesteps=args.timesteps,
                       time_limit_min=args.time_limit_min)
    except (FileNotFoundError, FileExistsError, ValueError) as err:
        raise CliError(str(err)) from None
    ev = config.get("eval")
    msg = f"{args.algo}: {config['num_timesteps']} timesteps -> {Path(args.out) / MODEL_FILE}"
    if config.get("steps_per_s"):
        msg += f" ({config['steps_per_s']:.1f} timesteps/s)"
    if ev:
        msg += f"; eval over {ev['episodes']} seeds: {ev['mean']:.1f} ± {ev['std']:.1f}"
    print(msg)
    return 0
