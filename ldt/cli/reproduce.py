"""`ldt reproduce`: the whole chain at a preset scale, writing results.md shaped like the paper's Table 3.

collect -> train-vae -> encode -> train dt, bc, bc-mlp -> eval (each behaviour policy and each offline
policy). Every stage runs through the same CLI verb a user would call, reads and writes only the
dataset and checkpoint contracts, and is skipped when a previous run finished it, so an interrupted
reproduction continues where it stopped (stages that can resume mid-way are given `--resume`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ldt.core.argtypes import positive_int
from ldt.core.errors import UsageError
from ldt.core.locks import hold
from ldt.core.precision import PRECISIONS
from ldt.benchmark.reproduce import PRESETS, Stages, data_stages, eval_rows, run_stage, torch_flags, train_policies, write_results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=list(PRESETS), default="tiny", help="the scale of every stage")
    parser.add_argument("--out", type=Path, required=True, help="folder for every dataset, checkpoint and result")
    parser.add_argument("--workers", type=positive_int, default=2, help="parallel episodes in collect and eval")
    parser.add_argument("--behaviour", action="append", default=None, metavar="SPEC",
                        help="replace the preset's behaviour policies (repeatable), e.g. ppo:runs/ppo")
    parser.add_argument("--episodes", type=positive_int, default=None, help="override the preset's collected episodes")
    parser.add_argument("--eval-episodes", type=positive_int, default=None, help="override the preset's eval episodes")
    parser.add_argument("--data-only", action="store_true",
                        help="stop after the latent dataset (online policies, collect, VAE, encode)")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch threads of the training (PPO, VAE-GAN, offline) and encoding stages; the same "
                             "count remakes the same data (on a shared 2-core machine one "
                             "thread measured up to 5x faster than two for the VAE's convolutions)")
    # None keeps each verb's own default (train-vae / encode / eval: auto; train: fp32), so the default run is
    # the one the README reports; `--precision fp32 --envs-per-worker 1` is the pre-bf16, one-env-at-a-time run
    parser.add_argument("--precision", choices=PRECISIONS, default=None,
                        help="compute precision given to every torch stage (train-vae, encode, train, eval); "
                             "default: each verb's own")
    # refused at parse time, not after an hour of training when the first eval row reads it
    parser.add_argument("--envs-per-worker", type=positive_int, default=None,
                        help="envs stepped in lockstep per eval worker (ldt eval's default if not given)")


def run(args) -> int:
    preset = PRESETS[args.preset]
    out: Path = args.out.resolve()
    hold(out)  # one reproduction per folder (ldt.core.locks); its stages lock their own sub-folders
    out.mkdir(parents=True, exist_ok=True)
    stages = Stages(out, args.preset)
    t_start = time.perf_counter()
    behaviour = list(args.behaviour or preset.behaviour) + train_policies(stages, preset, out, args.threads)
    if not behaviour:
        raise UsageError("no behaviour policies: give --behaviour SPEC")
    latent = data_stages(stages, preset, args, out, behaviour)
    if getattr(args, "data_only", False):  # `ldt benchmark` trains and evaluates the methods itself
        print(f"[reproduce] data ready: {latent}")
        return 0
    for model in preset.offline:
        ckpt = out / model
        argv = ["train", model, "--dataset", str(latent), "--out", str(ckpt), "--preset", preset.stage_preset,
                *torch_flags(args)]
        if preset.offline_steps:
            argv += ["--steps", str(preset.offline_steps)]
        run_stage(stages, f"train-{model}", argv + (["--resume"] if ckpt.exists() else []))
    rows = [(spec, "online" if spec.split(":")[0] in ("ppo", "ppo-lstm") else "scripted", spec)
            for spec in behaviour] + [(str(out / m), "offline", m) for m in preset.offline]
    eval_rows(stages, preset, args, out, rows)
    write_results(out, rows, behaviour, args.preset, time.perf_counter() - t_start)
    print(f"[reproduce] results: {out / 'results.md'}")
    return 0


