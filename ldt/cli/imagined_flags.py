"""`ldt train`'s imagination flags: `--imagined` / `--imagined-fraction` (an `ldt imagine` dataset mixed into the
batches of dt, bc and reinformer), and `--world-model` with its rollout knobs (mopo: rollouts of its own policy
in a world model during training, ldt.training.mopo)."""

from __future__ import annotations

from ldt.core.errors import UsageError
from ldt.models.peers.configuration_peers import MOPO_FIELDS  # (no d3rlpy import: the config module alone)


def add_imagined_arguments(parser) -> None:
    from ldt.core.argtypes import nonneg_float, positive_float, positive_int, unit_interval

    parser.add_argument("--imagined", metavar="ID_OR_DIR", help="also learn from an `ldt imagine` dataset")
    parser.add_argument("--imagined-fraction", type=positive_float, default=0.25, metavar="F",
                        help="share of each batch's windows that end on --imagined's dreamt frames (at most 0.5)")
    parser.add_argument("--world-model", metavar="ID_OR_DIR",
                        help="mopo: the `ldt train-world-model` checkpoint its policy's rollouts are dreamt in")
    parser.add_argument("--rollouts", type=positive_int, help="mopo: dreams a rollout round (cpu preset 2000)")
    parser.add_argument("--rollout-horizon", type=positive_int, help="mopo: dreamt steps a rollout (default 5)")
    parser.add_argument("--rollout-every", type=positive_int, help="mopo: updates between rollout rounds")
    parser.add_argument("--real-ratio", type=unit_interval, help="mopo: share of each batch from the real data (0.5)")
    parser.add_argument("--uncertainty-penalty", type=nonneg_float, metavar="LAMBDA",
                        help="mopo: a dreamt reward becomes r - LAMBDA x std(real rewards) x disagreement (1.0)")
    parser.add_argument("--base", choices=("sac", "td3bc"), help="mopo: its actor-critic (default sac, MOPO's)")


def imagination_overrides(args) -> dict:
    """The trainer's options from these flags; refused where they cannot apply."""
    from ldt.models.registry import model_trainer

    # mopo's flags on another model: refused here by flag name (dt and bc would only see unknown config fields);
    # that mopo has its world model is the trainer's check (ldt.training.peers), for the library's callers too
    out = {k: getattr(args, k) for k in MOPO_FIELDS if getattr(args, k, None) is not None}
    if args.model != "mopo" and (args.world_model or out):
        flag = "--world-model" if args.world_model else "--" + next(iter(out)).replace("_", "-")
        raise UsageError(f"{flag}: only mopo rolls its policy out in a world model while it trains "
                         f"(`ldt imagine` makes imagined data for {args.model})")
    if args.world_model:
        out["world_model"] = args.world_model
    if args.imagined:
        if model_trainer(args.model) is not None:  # the d3rlpy peers sample their own batches
            raise UsageError(f"--imagined: {args.model} trains with its own sampler; dt, bc and reinformer take "
                             "imagined data (mopo dreams its own: --world-model)")
        if args.imagined_fraction > 0.5:
            raise UsageError(f"--imagined-fraction {args.imagined_fraction}: at most 0.5 (half a batch imagined)")
        out["imagined"] = {"repo_id": args.imagined, "fraction": args.imagined_fraction}
    return out


__all__ = ["add_imagined_arguments", "imagination_overrides"]
