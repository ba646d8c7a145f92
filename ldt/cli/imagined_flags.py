"""`--imagined` / `--imagined-fraction` of `ldt train`: imagined data (`ldt imagine`) mixed into the batches."""

from __future__ import annotations

from ldt.core.errors import UsageError


def add_imagined_arguments(parser) -> None:
    from ldt.core.argtypes import positive_float

    parser.add_argument("--imagined", metavar="ID_OR_DIR", help="also learn from an `ldt imagine` dataset")
    parser.add_argument("--imagined-fraction", type=positive_float, default=0.25, metavar="F",
                        help="share of each batch's windows that end on --imagined's dreamt frames (at most 0.5)")


def imagined_option(model: str, dataset: str, fraction: float) -> dict:
    """`ldt train --imagined DATASET --imagined-fraction F` as the trainer's option; refused where it cannot apply."""
    from ldt.models.registry import model_trainer

    if model_trainer(model) is not None:  # the d3rlpy peers sample their own batches
        raise UsageError(f"--imagined: {model} trains with its own sampler; dt, bc and reinformer take imagined data")
    if fraction > 0.5:
        raise UsageError(f"--imagined-fraction {fraction}: at most 0.5 (half a batch imagined)")
    return {"repo_id": dataset, "fraction": fraction}


__all__ = ["add_imagined_arguments", "imagined_option"]
