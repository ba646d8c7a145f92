"""Choosing a run's snapshot on validation seeds: every snapshot scored, the best copied to RUN/selected/.

With a world model (`world_model=`) the snapshots are scored in its dream instead (ldt.evaluation.dream): the
same number of episodes, started from the world model's held-out episodes, with no renderer and no encoder, so
many more episodes cost what a few real ones do. No env seed is played, so the selection records none."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ldt.data.contracts import ContractError
from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds
from ldt.evaluation.loop import EvalConfig, evaluate
from ldt.core.atomic import atomic_write_text
from ldt.core.checked_reads import read_json
from ldt.core.errors import DataError
from ldt.evaluation.selection_record import policy_spec, record_choice
from ldt.training.snapshots import list_snapshots


CURVE = "validation.json"
SELECTED = "selected"


def _load_curve(path: Path, settings: dict) -> dict:
    """Scores already saved by an earlier, interrupted search with the same settings (else none). A file that is
    not what this function writes is refused in one line naming it and the field, before anything is rewritten."""
    if not path.is_file():
        return {}
    saved = read_json(path, what="validation JSON")
    if saved.get("settings") != settings:
        return {}
    scores = saved.get("scores")
    if not isinstance(scores, dict):
        raise DataError(f"{path}: field 'scores' is not an object of step -> score; remove the file to score again")
    out = {}
    for k, v in scores.items():
        mean = v.get("mean") if isinstance(v, dict) else None
        if not str(k).isdigit() or isinstance(mean, bool) or not isinstance(mean, (int, float)):
            raise DataError(f"{path}: scores[{k!r}] is not a step with a numeric 'mean'; remove the file to score "
                            "again")
        out[int(k)] = v
    return out


def select_checkpoint(run: str | Path, episodes: int = 5, seed: int = DEFAULT_VAL_SEED, max_steps: int | None = None,
                      workers: int = 1, renderer: str = "exact", device: str | None = None,
                      world_model: str | None = None) -> dict:
    """Score every snapshot of `run` on validation seeds (or in `world_model`'s dream); write RUN/validation.json
    and RUN/selected/."""
    run = Path(run)
    snaps = list_snapshots(run)
    if not snaps:
        raise ContractError(f"{run}: no snapshots/ to choose from; train with `--snapshots N` (ldt train)")
    settings = {"episodes": episodes, "seed": seed, "max_steps": max_steps, "renderer": renderer}
    if world_model:  # (absent otherwise: a real search saved before this option resumes)
        settings = {"episodes": episodes, "seed": seed, "max_steps": max_steps, "world_model": str(world_model)}
    curve_path = run / CURVE
    scores = _load_curve(curve_path, settings)
    for step, folder in snaps:
        if step in scores:
            continue
        res = _score(policy_spec(folder), episodes, seed, max_steps, workers, renderer, device, world_model)
        scores[step] = {"mean": float(res["mean"]), "std": float(res["std"]), "returns": list(res["returns"])}
        atomic_write_text(curve_path, json.dumps({"settings": settings, "scores": {str(k): v for k, v in
                                                                                   sorted(scores.items())}},
                                                 indent=2) + "\n")
    steps = [s for s, _ in snaps]
    means = [scores[s]["mean"] for s in steps]
    best = int(np.argmax(means))  # the first of equal means: the cheaper checkpoint
    chosen = steps[best]
    result = {"settings": settings, "scores": {str(s): scores[s] for s in steps}, "steps": steps, "means": means,
              "chosen_step": chosen, "rising": best == len(steps) - 1,
              "val_seeds": [] if world_model else draw_seeds(seed, episodes)}
    _write_selected(run, dict(snaps)[chosen], result)
    atomic_write_text(curve_path, json.dumps(result, indent=2) + "\n")
    note = " (the last snapshot: the curve is still rising)" if result["rising"] else ""
    where = f"dream means in {world_model}" if world_model else "validation means"
    print(f"ldt select-checkpoint: step {chosen}{note}; {where} "
          f"{', '.join(f'{s}: {m:.1f}' for s, m in zip(steps, means))} -> {run / SELECTED}")
    return result


def _score(spec: str, episodes: int, seed: int, max_steps: int | None, workers: int, renderer: str,
           device: str | None, world_model: str | None) -> dict:
    if world_model:
        from ldt.evaluation.dream import dream_evaluate

        return dream_evaluate(spec, world_model, episodes=episodes, seed=seed, max_steps=max_steps or 1000)
    return evaluate(EvalConfig(policy=spec, episodes=episodes, seed=seed, max_steps=max_steps, workers=workers,
                               validation=True, renderer=renderer, device=device))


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


