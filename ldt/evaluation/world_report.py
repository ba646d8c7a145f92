"""The world model's report card, on held-out episodes: open-loop latent error at horizons 1, 5, 15, 50 against
copying the last latent and a linear model; reward correlation and the AUROC of tile events (a positive reward);
termination AUROC; the rank correlation of the ensemble's disagreement with its one-step error; and the
disagreement a dream stops at (its 95th percentile on holdout). Written to metrics.json, a figure and the card.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.data.transitions import Transitions
from ldt.evaluation.rollout import HORIZONS, rollout



RETURN_HORIZONS = (50, 200)  # steps of a replayed return: a short dream, and a typical one at the 303-episode scale


def _auroc(labels: np.ndarray, scores: np.ndarray) -> float | None:
    from sklearn.metrics import roc_auc_score

    labels = np.asarray(labels).astype(bool)
    return float(roc_auc_score(labels, scores)) if 0 < labels.sum() < len(labels) else None


def one_step(model, data: Transitions, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The ensemble's one-step prediction at `rows` (real history), with the true next latent's error."""
    out = model.step(*data.history(rows, model.config.history))
    has_next = rows + 1 < data.end[rows]
    target = data.z[np.minimum(rows + 1, data.end[rows] - 1)]
    err = (((out["z"] - target) / model.z_std) ** 2).mean(-1).numpy()
    return {"reward": out["reward"].numpy(), "term": out["term"].numpy(), "uncertainty": out["uncertainty"].numpy(),
            "error": np.where(has_next, err, np.nan)}


def _linear_fit(data: Transitions, rows: np.ndarray, z_mean, z_std) -> np.ndarray:
    """Least squares: the normalised latent change from [z_t, a_t, 1] (the linear baseline)."""
    rows = rows[rows + 1 < data.end[rows]]
    zn = (data.z.numpy() - z_mean) / z_std
    x = np.concatenate([zn[rows], data.a.numpy()[rows], np.ones((len(rows), 1))], axis=1)
    w, *_ = np.linalg.lstsq(x, zn[rows + 1] - zn[rows], rcond=None)
    return w


def open_loop(model, data: Transitions, starts: np.ndarray, train_rows: np.ndarray,
              horizons=HORIZONS) -> dict[str, dict[int, float]]:
    """Mean squared error (in units of the latent's spread) of latents predicted h steps ahead with the real
    actions, for the model, copy-the-last-latent and the linear model; starts must have max(horizons) steps."""
    z_mean, z_std = model.z_mean.numpy(), model.z_std.numpy()
    w = _linear_fit(data, train_rows, z_mean, z_std)
    zn = (data.z.numpy() - z_mean) / z_std
    lin = zn[starts].copy()
    errs = {"model": {}, "copy_last": {}, "linear": {}}
    for k, out in rollout(model, data, starts, max(horizons)):
        act = data.a.numpy()[starts + k - 1]
        lin = lin + np.concatenate([lin, act, np.ones((len(lin), 1))], axis=1) @ w
        if k in horizons:
            truth = zn[starts + k]
            pred = (out["z"].numpy() - z_mean) / z_std
            errs["model"][k] = float(((pred - truth) ** 2).mean())
            errs["copy_last"][k] = float(((zn[starts] - truth) ** 2).mean())
            errs["linear"][k] = float(((lin - truth) ** 2).mean())
    return errs


def replayed_returns(model, data: Transitions, hold_eps, horizons=RETURN_HORIZONS) -> dict:
    """Does a dream's return mean anything? From the first PREFIX real steps of each held-out episode the model
    replays that episode's real actions open loop (no uncertainty stop); per horizon h: the predicted and the real
    return over those h steps, averaged over the episodes that last that long, and their correlation across them."""
    from ldt.models.world.dreaming import PREFIX, DreamBatch

    lengths = {int(e): int(len(data.rows_of([e]))) for e in hold_eps}
    eps = [e for e, n in lengths.items() if n > PREFIX + min(horizons)]
    if not eps:
        return {}
    longest = min(max(horizons), max(lengths[e] for e in eps) - PREFIX)
    dreams = DreamBatch(model, data, eps, max_steps=PREFIX + longest, stop_uncertainty=float("inf"))
    pred, real = np.zeros((len(eps), longest)), np.zeros((len(eps), longest))
    for k in range(longest):
        rows = np.minimum(dreams.now + k, data.end[dreams.firsts] - 1)
        res = dreams.step(data.a[rows].numpy())
        pred[:, k], real[:, k] = res["reward"], data.r[rows].numpy()
    out = {}
    for h in horizons:
        ok = np.array([lengths[e] >= PREFIX + h for e in eps]) & (h <= longest)
        if ok.sum() < 2:
            continue
        p, r = pred[ok, :h].sum(1), real[ok, :h].sum(1)
        out[int(h)] = {"episodes": int(ok.sum()), "predicted": float(p.mean()), "real": float(r.mean()),
                       "correlation": float(np.corrcoef(p, r)[0, 1]) if p.std() > 0 and r.std() > 0 else None}
    return out


def report(model, data: Transitions, train_eps, hold_eps) -> dict:
    from scipy.stats import pearsonr, spearmanr

    hold = data.rows_of(hold_eps)
    train = data.rows_of(train_eps)
    step = one_step(model, data, hold)
    r_true = data.r.numpy()[hold]
    ok = ~np.isnan(step["error"])
    horizon = max(h for h in HORIZONS if np.any(hold + h < data.end[hold])) if len(hold) else 1
    horizons = tuple(h for h in HORIZONS if h <= horizon)
    starts = hold[hold + max(horizons) < data.end[hold]]
    starts = starts[:: max(1, len(starts) // 400)]  # at most ~400 rollouts: the card stays cheap
    return {
        "holdout_frames": int(len(hold)),
        "open_loop_error": open_loop(model, data, starts, train, horizons) if len(starts) else {},
        "open_loop_starts": int(len(starts)),
        "reward_correlation": float(pearsonr(step["reward"], r_true)[0]) if np.std(r_true) > 0 else None,
        "tile_event_auroc": _auroc(r_true > 0, step["reward"]),
        "termination_auroc": _auroc(data.term.numpy()[hold], step["term"]),
        "holdout_terminations": int(data.term.numpy()[hold].sum()),  # none: no AUROC (CarRacing mostly truncates)
        "uncertainty_error_spearman": float(spearmanr(step["uncertainty"][ok], step["error"][ok])[0])
        if ok.sum() > 2 else None,
        "stop_uncertainty": float(np.quantile(step["uncertainty"], 0.95)) if len(hold) else None,
        "replayed_returns": replayed_returns(model, data, hold_eps),
    }


def _figure(metrics: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errs = metrics["open_loop_error"]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for name, style in (("model", "o-"), ("copy_last", "s--"), ("linear", "^:")):
        hs = sorted(int(h) for h in errs.get(name, {}))
        ax.plot(hs, [errs[name][h] for h in hs], style, label=name.replace("_", " "))
    ax.set_xscale("log")
    ax.set_xlabel("open-loop horizon (steps)")
    ax.set_ylabel("latent MSE (units of its spread²)")
    ax.set_title("world model on held-out episodes")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "open_loop_error.png", dpi=110)
    plt.close(fig)


def write_report(model, data: Transitions, train_eps, hold_eps, out: Path, extra: dict) -> dict:
    """metrics.json and open_loop_error.png of the checkpoint in `out`; sets the dream's stop in the config (the
    card is written after the weights: huggingface_hub's save_pretrained writes a README of its own)."""
    metrics = report(model, data, train_eps, hold_eps)
    model.config.stop_uncertainty = metrics["stop_uncertainty"]
    metrics = {**metrics, **extra}
    if metrics["open_loop_error"]:
        from ldt.evaluation.world_frames import decoded_frames

        metrics["decoded"] = decoded_frames(model, data, hold_eps, out)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if metrics["open_loop_error"]:
        _figure(metrics, out)
    return metrics


__all__ = ["one_step", "open_loop", "report", "write_report"]
