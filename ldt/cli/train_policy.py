"""`ldt train-policy ppo|ppo-lstm`: the paper's online behaviour policies, trained with SB3 (Table 1).

The verb: its flags and `run`. The work is in `ldt.models.ppo` (config and presets, envs, training, card); the names
below are re-exported so `from ldt.cli.train_policy import PRESETS, build_model, ...` keeps working.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ldt.core.argtypes import nonneg_int, positive_float, positive_int
from ldt.env.factory import add_renderer_argument, renderer_from_args
from ldt.core.errors import UsageError
from ldt.cli.renamed import add_renamed, preset_name
from ldt.models.ppo.config import ALGOS, MODEL_FILE, PRESET_ALIASES, PRESETS, preset_config
from ldt.training.ppo import train


def add_arguments(parser) -> None:
    parser.add_argument("algo", choices=ALGOS, help="ppo (SB3 PPO, CnnPolicy) or ppo-lstm (RecurrentPPO, CnnLstmPolicy)")
    parser.add_argument("--out", required=True, help="output folder (a Hub model repo: model.zip, config.json, README.md)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="cpu", type=preset_name(PRESET_ALIASES),
                        help="paper = Table 1 exactly (4e6 steps, for a GPU); cpu = a short run on 2 CPU cores "
                             "(called quick before)")
    parser.add_argument("--timesteps", type=positive_int, help="total timesteps (policy decisions over all envs)")
    parser.add_argument("--n-envs", type=positive_int, help="parallel envs (changes the rollout size)")
    parser.add_argument("--n-steps", type=positive_int, help="rollout steps per env per update")
    parser.add_argument("--batch-size", type=positive_int, help="minibatch size")
    parser.add_argument("--save-every", type=positive_int, help="checkpoint period in timesteps")
    parser.add_argument("--eval-episodes", type=nonneg_int, help="evaluation episodes at the end (0 = none)")
    parser.add_argument("--eval-max-steps", type=positive_int, help="cut evaluation episodes at this many steps")
    parser.add_argument("--seed", type=nonneg_int, help="training seed")
    add_renamed(parser, "--threads", "--torch-threads", type=positive_int, help="torch CPU threads (cpu preset: 1)")
    parser.add_argument("--episode-steps", type=positive_int, help="cut training episodes at this many env frames")
    parser.add_argument("--time-limit-min", type=positive_float, help="stop training after this many minutes (then save, eval)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    add_renderer_argument(parser)  # recorded in config.json (env_id, renderer)
    parser.add_argument("--subproc", action="store_true", help="one process per env (SubprocVecEnv)")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="SB3's own training log; keeps third-party output too (lerobot, FFmpeg, SVT-AV1)")


FLAG_OF = {"torch_threads": "--threads"}  # config fields named otherwise on the command line


def run(args) -> int:
    overrides = {k: getattr(args, k) for k in ("timesteps", "n_envs", "n_steps", "batch_size", "save_every",
                                               "eval_episodes", "eval_max_steps", "seed", "time_limit_min",
                                               "episode_steps")
                 if getattr(args, k) is not None}
    if args.threads is not None:
        overrides["torch_threads"] = args.threads
    if args.resume and set(overrides) - {"timesteps", "time_limit_min"}:
        extra = sorted(set(overrides) - {"timesteps", "time_limit_min"})
        raise UsageError(f"--resume keeps the run's settings; only --timesteps and --time-limit-min may be given "
                       f"(got {', '.join(FLAG_OF.get(k, '--' + k.replace('_', '-')) for k in extra)})")
    if args.resume:
        cfg = None  # the run's own config.json; train() applies the two allowed overrides
    else:
        cfg = replace(preset_config(args.preset), **overrides)
    if cfg is not None and cfg.n_envs * cfg.n_steps % cfg.batch_size and not args.resume:
        print(f"note: rollout size {cfg.n_envs * cfg.n_steps} is not a multiple of batch size {cfg.batch_size}")
    # train raises ldt.core.errors for bad input (cli.main prints them); anything else is a bug with its traceback
    config = train(args.algo, args.out, args.preset, cfg, resume=args.resume, renderer=renderer_from_args(args),
                   subproc=args.subproc, verbose=args.verbose, timesteps=args.timesteps,
                   time_limit_min=args.time_limit_min)
    ev = config.get("eval")
    msg = (f"{args.algo}: {config['num_timesteps']} timesteps -> {Path(args.out) / MODEL_FILE} "
           f"(TensorBoard logs {Path(args.out) / 'tensorboard'})")
    if config.get("steps_per_s"):
        msg += f" ({config['steps_per_s']:.1f} timesteps/s)"
    if ev:
        msg += f"; eval over {ev['episodes']} seeds: {ev['mean']:.1f} ± {ev['std']:.1f}"
    print(msg)
    return 0
