"""`ldt train MODEL`: train a latent policy (dt, bc, bc-mlp, reinformer, or a d3rlpy peer) on a latent dataset.

The training itself is ldt.training.offline's (`train(...)`, the library call); this module is the command: its
flags and their checks; `--select-target` then searches the DT's target on validation seeds (ldt.cli.target_flags).
"""

from __future__ import annotations

from ldt.core.argtypes import (positive_int, nonneg_int, finite_float, positive_float, nonneg_float,
                               comma_list, index_set, open_unit, unit_interval)
from ldt.core.errors import UsageError
from ldt.models.registry import MODEL_TYPES  # the registry of model types (ldt.models.registry), a live view
from ldt.cli.renamed import add_renamed
from ldt.core.devices import add_device_argument
from ldt.core.precision import add_precision_argument
from ldt.core.filenames import STATE_DIR
from ldt.cli.imagined_flags import add_imagined_arguments, imagination_overrides
from ldt.cli.target_flags import add_target_arguments, select_after_training, target_candidates


def add_arguments(parser) -> None:
    parser.add_argument("model", choices=MODEL_TYPES, help="dt (return-conditioned), bc (transformer), bc-mlp, "
                        "reinformer (DT conditioned on its own max-return prediction), d3rlpy's iql, cql, td3bc, "
                        "d3rlpy-dt, and mopo (an actor-critic also on its rollouts in --world-model)")
    parser.add_argument("--dataset", required=True, metavar="ID_OR_DIR", help="latent dataset (Hub id or folder)")
    parser.add_argument("--out", required=True, metavar="DIR", help="checkpoint folder to write")
    parser.add_argument("--preset", choices=("tiny", "cpu", "paper"), default="paper", help="number presets")
    parser.add_argument("--steps", type=positive_int, help="gradient steps")
    parser.add_argument("--epochs", type=positive_float,
                        help="instead of --steps: passes over the dataset's frames (steps = epochs x frames / batch)")
    add_renamed(parser, "--context", "--stack", type=positive_int, metavar="K",  # --stack: bc-mlp's older name
                help="history length K: the steps the policy sees (every learner: dt, bc, bc-mlp, reinformer, "
                     "and the d3rlpy peers, whose Q-learners then see K stacked latents)")
    parser.add_argument("--window", type=positive_int, help="bc-mlp: steps per training window (default 20)")
    parser.add_argument("--batch-size", type=positive_int, help="windows per gradient step (default: the preset's)")
    parser.add_argument("--lr", type=positive_float, help="learning rate after the warm-up (default: the preset's)")
    parser.add_argument("--warmup-steps", type=nonneg_int, help="linear lr warm-up steps (default: --warmup-fraction)")
    parser.add_argument("--warmup-fraction", type=nonneg_float, help="warm-up as a fraction of the steps (default 0.1)")
    parser.add_argument("--hidden-size", type=positive_int, help="width of the network (default: the preset's)")
    parser.add_argument("--n-layer", type=positive_int, help="transformer blocks, or MLP layers (default: the preset's)")
    parser.add_argument("--action-mode", choices=("continuous", "discrete"),
                        help="continuous: tanh-bounded actions, MSE; discrete: CarRacing's 5 actions, cross-entropy")
    parser.add_argument("--target-return", type=finite_float,
                        help="default evaluation target recorded in the checkpoint (default: best episode return)")
    add_renamed(parser, "--behaviour-index", "--policies", metavar="IDX,...",
                help="train only on the episodes of these behaviour policies (their policy_index)")
    parser.add_argument("--top-percent", type=positive_float, metavar="X",
                        help="train only on the best X%% of episodes by return (filtered BC: CORL's 10%%-BC is 10)")
    add_imagined_arguments(parser)  # --imagined, --imagined-fraction; mopo's --world-model and rollout knobs
    parser.add_argument("--rtg-column", metavar="NAME",
                        help="dataset column the return tokens read (default return_to_go; e.g. one that "
                             "`ldt relabel` wrote)")
    parser.add_argument("--use-state", action="store_true",
                        help="also feed the car's telemetry (the dataset's observation.state: speed, wheel speeds, "
                             "steering, angular velocity) with each latent; off by default (the paper's latent-only "
                             "input)")
    parser.add_argument("--expectile", type=open_unit, help="reinformer: tau of the max-return expectile (default 0.99)")
    parser.add_argument("--history-dropout", type=unit_interval,
                        help="reinformer: probability a training window keeps only its last L steps (Elastic DT)")
    parser.add_argument("--eval-contexts", metavar="K1,K2,...",
                        help="reinformer: history lengths searched at each evaluation step (Elastic DT)")
    add_target_arguments(parser)  # --select-target, --val-episodes, --val-seed, --val-max-steps
    parser.add_argument("--seed", type=nonneg_int, help="training seed: weights, batches, dropout (default: the preset's, 0)")
    parser.add_argument("--snapshots", type=nonneg_int, metavar="N",
                        help="keep N log-spaced checkpoints (steps/2^(N-1) ... steps) in DIR/snapshots/ for "
                             "`ldt select-checkpoint`")
    parser.add_argument("--threads", type=positive_int,
                        help="torch CPU threads (default: torch's choice; 1 is faster on a busy machine)")
    parser.add_argument("--compile", action="store_true",
                        help="torch.compile the model (on 2 CPU cores it did not pay: see scripts/bench_dt.py)")
    parser.add_argument("--resume", action="store_true", help=f"continue from DIR/{STATE_DIR}")
    add_precision_argument(parser, default="fp32")
    add_device_argument(parser)


def run(args) -> int:
    import torch  # here, not at the top: `ldt train --help` stays fast

    from ldt.training.offline import train

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.steps is not None and args.epochs is not None:
        raise UsageError("give --steps or --epochs, not both")
    overrides = {k: getattr(args, k) for k in ("steps", "epochs", "context", "window", "batch_size", "lr",
                                               "warmup_steps", "warmup_fraction", "hidden_size", "n_layer", "action_mode",
                                               "seed", "rtg_column", "expectile", "history_dropout", "snapshots")
                 if getattr(args, k, None) is not None}
    if getattr(args, "use_state", False):
        overrides["use_state"] = True
    overrides.update(imagination_overrides(args))  # --imagined; mopo's --world-model and rollout knobs
    if args.eval_contexts:
        overrides["eval_contexts"] = comma_list(args.eval_contexts, "--eval-contexts", int)
    candidates = target_candidates(args)
    try:
        out = train(args.model, args.dataset, args.out, preset=args.preset, overrides=overrides,
                    policies=index_set(args.behaviour_index, "--behaviour-index"), target_return=args.target_return,
                    resume=args.resume, compile=args.compile, precision=args.precision,
                    top_percent=args.top_percent, device=args.device)
        if candidates:
            select_after_training(args, out, candidates)
    except FileNotFoundError as err:  # LdtErrors reach the CLI as they are; other errors are bugs
        raise UsageError(str(err)) from None
    return 0


__all__ = ["add_arguments", "run"]
