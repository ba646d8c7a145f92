"""`ldt select-checkpoint`: score a run's log-spaced snapshots on validation seeds and keep the best one.

    ldt train dt --dataset LATENT --out RUN --steps 8000 --snapshots 4   # RUN/snapshots/step-0001000 ... 0008000
    ldt select-checkpoint --policy RUN --episodes 5                      # RUN/validation.json, RUN/selected/

Every snapshot (`ldt.snapshots`) drives the same validation episodes (env seeds drawn from `--seed`, disjoint
from the test seeds `ldt eval` uses by default and refused where they meet the training seeds); the best mean
wins (ties: the earlier snapshot). `RUN/validation.json` holds the curve (return vs updates) and says whether
the choice is the last snapshot (the curve still rising: a longer run may do better). `RUN/selected/` is a copy of
the chosen snapshot whose config.json records the search and the validation seeds, so `ldt eval --policy
RUN/selected` refuses to test on them. Each snapshot's score is saved as it finishes: a killed search resumes.
A LeRobot run (`ldt train-lerobot ... --snapshots N`) is chosen the same way; its config.json stays LeRobot's own
(draccus reads no extra key), the search and the validation seeds go to `selected/ldt_selection.json` instead,
which `ldt eval --policy lerobot:RUN/selected` reads.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ldt.contracts import ContractError
from ldt.env import DEFAULT_VAL_SEED, add_validation_arguments, draw_seeds, renderer_from_args
from ldt.evaluation import EvalConfig, evaluate
from ldt.runs import atomic_write_text
from ldt.selection_record import policy_spec, record_choice
from ldt.snapshots import list_snapshots

CURVE = "validation.json"
SELECTED = "selected"


def _load_curve(path: Path, settings: dict) -> dict:
    """Scores already saved by an earlier, interrupted search with the same settings (else none)."""
    if not path.is_file():
        return {}
    saved = json.loads(path.read_text())
    return {int(k): v for k, v in saved.get("scores", {}).items()} if saved.get("settings") == settings else {}


def select_checkpoint(run: str | Path, episodes: int = 5, seed: int = DEFAULT_VAL_SEED, max_steps: int | None = None,
                      workers: int = 1, renderer: str = "exact") -> dict:
    """Score every snapshot of `run` on validation seeds; write RUN/validation.json and RUN/selected/."""
    run = Path(run)
    snaps = list_snapshots(run)
    if not snaps:
        raise ContractError(f"{run}: no snapshots/ to choose from; train with `--snapshots N` (ldt train)")
    settings = {"episodes": episodes, "seed": seed, "max_steps": max_steps, "renderer": renderer}
    curve_path = run / CURVE
    scores = _load_curve(curve_path, settings)
    for step, folder in snaps:
        if step in scores:
            continue
        res = evaluate(EvalConfig(policy=policy_spec(folder), episodes=episodes, seed=seed, max_steps=max_steps,
                                  workers=workers, validation=True, fast_env=renderer))
        scores[step] = {"mean": float(res["mean"]), "std": float(res["std"]), "returns": list(res["returns"])}
        atomic_write_text(curve_path, json.dumps({"settings": settings, "scores": {str(k): v for k, v in
                                                                                   sorted(scores.items())}},
                                                 indent=2) + "\n")
    steps = [s for s, _ in snaps]
    means = [scores[s]["mean"] for s in steps]
    best = int(np.argmax(means))  # the first of equal means: the cheaper checkpoint
    chosen = steps[best]
    result = {"settings": settings, "scores": {str(s): scores[s] for s in steps}, "steps": steps, "means": means,
              "chosen_step": chosen, "rising": best == len(steps) - 1, "val_seeds": draw_seeds(seed, episodes)}
    _write_selected(run, dict(snaps)[chosen], result)
    atomic_write_text(curve_path, json.dumps(result, indent=2) + "\n")
    note = " (the last snapshot: the curve is still rising)" if result["rising"] else ""
    print(f"ldt select-checkpoint: step {chosen}{note}; validation means "
          f"{', '.join(f'{s}: {m:.1f}' for s, m in zip(steps, means))} -> {run / SELECTED}")
    return result


def _write_selected(run: Path, folder: Path, result: dict) -> None:
    """RUN/selected: the chosen snapshot, its config.json recording the search (replaced whole on a rerun)."""
    dest, tmp = run / SELECTED, run / (SELECTED + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(folder, tmp)
    search = {k: result[k] for k in ("steps", "means", "chosen_step", "rising", "settings")}
    record_choice(tmp, result["val_seeds"], checkpoint_search=search)
    old = run / (SELECTED + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        dest.rename(old)
    tmp.rename(dest)
    shutil.rmtree(old, ignore_errors=True)


def add_arguments(parser) -> None:
    parser.add_argument("--policy", required=True, type=Path, metavar="RUN", help="a run folder with snapshots/")
    add_validation_arguments(parser, "snapshot")  # the renderer is recorded in validation.json's settings


def run(args) -> int:
    select_checkpoint(args.policy, episodes=args.episodes, seed=args.seed, max_steps=args.max_steps,
                      workers=args.workers, renderer=renderer_from_args(args))
    return 0


__all__ = ["select_checkpoint", "add_arguments", "run", "CURVE", "SELECTED"]
