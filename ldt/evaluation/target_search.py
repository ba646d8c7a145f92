"""Choose a return-conditioned checkpoint's target return on validation seeds (`ldt select-target`, `ldt train
--select-target` and the benchmark's `select` cells all call `select_target` here).

    ldt select-target --policy DIR --candidates 600,800,1000 [--episodes 20] [--seed S] [--max-steps T]

Each candidate drives the same validation episodes (env seeds drawn from `--seed`, refused where they meet the
training seeds); the best mean wins. config.json and the card record the target, the validation seeds and the
search, and `ldt eval` then refuses to test on those seeds. `ldt train dt --select-target` does the same right
after training; this verb does it on a finished checkpoint without loading its dataset again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.core.filenames import STATE_DIR
from ldt.data.contracts import ContractError
from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds
from ldt.evaluation.loop import EvalConfig, evaluate
from ldt.core.checked_reads import read_json
from ldt.core.runs import atomic_write_text
from ldt.evaluation.selection_record import record_choice

CONDITIONED = ("dt",)          # model types that take a target return (reinformer predicts its own)


def _checkpoint_config(out: Path) -> dict:
    if not (out / "config.json").is_file():
        raise ContractError(f"{out}: not a checkpoint folder (no config.json); select-target writes into a local "
                            "checkpoint (pull a Hub one with `ldt pull` first)")
    config = read_json(out / "config.json")
    if config.get("model_type") not in CONDITIONED:
        raise ContractError(f"{out}: model type {config.get('model_type')!r} is not conditioned on a target return "
                            f"(select-target applies to {', '.join(CONDITIONED)})")
    return config


def select_target(out: str | Path, candidates: list[float], episodes: int = 5, seed: int = DEFAULT_VAL_SEED,
                  max_steps: int | None = None, workers: int = 1, renderer: str = "exact",
                  device: str | None = None) -> dict:
    """Choose the checkpoint's evaluation target return among `candidates` on validation env seeds.

    Each candidate drives `episodes` episodes on the seeds drawn from `seed`; the best mean wins (ties: the
    first listed). config.json (and the training state's copy, so --resume keeps it) then records the target,
    the validation seeds and the search, with the renderer its episodes were drawn by (ldt.env.factory.Renderer).
    """
    out = Path(out)
    if not candidates:
        # worded for both callers: `ldt select-target --candidates/--episodes`, `ldt train --select-target/--val-episodes`
        raise ContractError("the target search needs at least one candidate return")
    if episodes < 1:
        raise ContractError(f"the target search needs at least 1 validation episode per candidate, got {episodes}")
    _checkpoint_config(out)
    means = []
    for target in candidates:
        res = evaluate(EvalConfig(policy=str(out), episodes=episodes, seed=seed, target_return=float(target),
                                  max_steps=max_steps, workers=workers, validation=True, renderer=renderer,
                                  device=device))
        means.append(round(float(res["mean"]), 3))
    best = int(np.argmax(means))  # argmax keeps the first of equal means
    search = {"candidates": [float(c) for c in candidates], "means": means, "episodes": episodes,
              "seed": seed, "max_steps": max_steps, "renderer": renderer}
    update = {"target_return": float(candidates[best]), "val_seeds": draw_seeds(seed, episodes),
              "target_search": search}
    for folder in (out, out / STATE_DIR):  # the training state's copy too: --resume keeps the choice
        if (folder / "config.json").exists():
            record_choice(folder, update["val_seeds"], **{k: v for k, v in update.items() if k != "val_seeds"})
    card = out / "README.md"
    if card.exists():
        text = card.read_text()
        heading = "\n\n## Target return (chosen on validation seeds)\n\n"
        text = text.split(heading)[0].rstrip()  # a second search replaces the first one's section
        atomic_write_text(card, text + heading +
                          f"Candidates {search['candidates']} scored {means} (mean return over {episodes} episodes "
                          f"on validation seeds {update['val_seeds']}); target return {update['target_return']:g}. "
                          "`ldt eval` refuses these seeds.\n")
    print(f"ldt select-target: target return {update['target_return']:g} chosen on {episodes} validation episodes "
          f"(means {dict(zip(search['candidates'], means))})")
    return update


def parse_candidates(text: str, flag: str = "--candidates") -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ContractError(f"{flag} must be comma-separated numbers, got {text!r}") from None
    if not values or not all(np.isfinite(values)):
        raise ContractError(f"{flag} needs finite candidate returns, got {text!r}")
    return values


__all__ = ["select_target", "parse_candidates", "DEFAULT_VAL_SEED", "CONDITIONED", "STATE_DIR"]
