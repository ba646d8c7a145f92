"""Linear probes from a latent dataset to speed, steering and pose (replayed from the episodes' seeds): R² on holdout."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ldt.core.atomic import atomic_write_text
from ldt.core.blas import single_threaded_blas
from ldt.cards.vae import PROBES_FILE, write_vae_card
from ldt.core.checked_reads import read_json
from ldt.env.factory import TELEMETRY_NAMES, car_telemetry, Renderer, make_env, renderer_of_meta
from ldt.core.errors import ContractError, UsageError
from ldt.data.frames import dataset_features, split_episodes
from ldt.hub import resolve_dataset
from ldt.data.contracts import LATENT_KEY, STATE_KEY, check_latent_features, read_columns, read_ldt_meta


QUANTITIES = ("speed", "steering_angle", "angular_velocity", "lateral_offset", "heading_error")
TELEMETRY_QUANTITIES = ("speed", "steering_angle", "angular_velocity")
FIG_TRAVERSAL = "fig_speed_traversal.png"
# ridge penalties tried, relative to the number of training rows (features are standardised)
RELATIVE_ALPHAS = tuple(10.0 ** k for k in range(-6, 2))


def track_pose(env) -> tuple[float, float]:
    """(lateral offset, heading error) of the car against the nearest segment of the track's centre line."""
    core = env.unwrapped
    xy = np.array([[t[2], t[3]] for t in core.track], dtype=np.float64)   # (P, 2), in driving order
    a, d = xy, np.roll(xy, -1, axis=0) - xy                               # segment starts, directions (P, 2)
    hull = core.car.hull
    p = np.array(hull.position, dtype=np.float64)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)  # (P,)
    i = int(np.argmin(np.sum((a + t[:, None] * d - p) ** 2, axis=1)))
    u = d[i] / np.linalg.norm(d[i])                                       # unit tangent
    rel = p - a[i]
    lateral = float(u[0] * rel[1] - u[1] * rel[0])                        # cross(u, rel): + = left of the line
    fx, fy = hull.GetWorldVector((0.0, 1.0))                              # the hull's forward axis
    heading = math.atan2(u[0] * fy - u[1] * fx, u[0] * fx + u[1] * fy)
    return lateral, heading


def on_road_mask(lateral_offset: np.ndarray, frame_index: np.ndarray) -> np.ndarray:
    """Frames after CarRacing's opening zoom (its first second) with the car within the road's half-width."""
    from gymnasium.envs.box2d.car_racing import FPS, TRACK_WIDTH

    return (np.abs(lateral_offset) <= TRACK_WIDTH) & (np.asarray(frame_index) >= FPS)


def replay_quantities(seeds: np.ndarray, actions: np.ndarray, rewards: np.ndarray, starts: np.ndarray,
                      ends: np.ndarray, renderer: Renderer = Renderer.EXACT, progress: bool = True) -> dict[str, np.ndarray]:
    """Every frame's QUANTITIES by replaying each episode's actions from its seed; float32 (N,) each."""
    from ldt.core.progress import progress_bar

    n = int(ends[-1]) if len(ends) else 0
    out = {q: np.empty(n, np.float32) for q in QUANTITIES}
    cols = [TELEMETRY_NAMES.index(q) for q in TELEMETRY_QUANTITIES]
    env = make_env(renderer, max_episode_steps=int(np.max(ends - starts)) + 1)
    try:
        for lo, hi in progress_bar(list(zip(starts, ends)), desc="replaying episodes", unit="ep", disable=not progress):
            env.reset(seed=int(seeds[lo]))
            for row in range(int(lo), int(hi)):
                tel = car_telemetry(env)
                for q, c in zip(TELEMETRY_QUANTITIES, cols):
                    out[q][row] = tel[c]
                out["lateral_offset"][row], out["heading_error"][row] = track_pose(env)
                _, reward, _, _, _ = env.step(actions[row])
                if np.float32(reward) != np.float32(rewards[row]):
                    raise ContractError(f"replay of the episode with seed {int(seeds[lo])} diverged at frame "
                                        f"{row - lo}: reward {reward:.6f} against the stored {rewards[row]:.6f}")
    finally:
        env.close()
    return out


# ---- ridge regression ------------------------------------------------------------------------

def r2_score(y: np.ndarray, pred: np.ndarray) -> float:
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - float(np.sum((y - pred) ** 2)) / ss_tot if ss_tot > 0 else float("nan")


def _ridge_solve(x: np.ndarray, y: np.ndarray, alphas) -> list[np.ndarray]:
    """Weights of ridge on centred x (n, D), y (n,) for each alpha, from one eigendecomposition of x'x."""
    with single_threaded_blas():  # threaded OpenBLAS beside torch's threads can stall: see ldt/core/blas.py
        evals, evecs = np.linalg.eigh(x.T @ x)                            # (D,), (D, D)
        proj = evecs.T @ (x.T @ y)                                        # (D,)
        return [evecs @ (proj / (evals + a)) for a in alphas]


def fit_ridge(z: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int = 5) -> dict:
    """Standardise z, pick the penalty by grouped K-fold CV (groups = episodes), refit on all of z.

    Returns `coef` (D,) and `intercept` in the raw latent's units (pred = z @ coef + intercept) and `alpha`.
    """
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    mu, sd = z.mean(0), z.std(0)
    sd = np.where(sd > 1e-8 * max(float(sd.max()), 1e-30), sd, 1.0)       # constant latent dims stay unscaled
    xs = (z - mu) / sd
    alphas = [r * len(z) for r in RELATIVE_ALPHAS]
    uniq = np.unique(groups)
    k = min(folds, len(uniq))
    if k >= 2:
        fold_of = {g: i % k for i, g in enumerate(np.random.default_rng(0).permutation(uniq))}
        fold = np.array([fold_of[g] for g in groups])
        sse = np.zeros(len(alphas))
        for f in range(k):
            tr, va = fold != f, fold == f
            xm, ym = xs[tr].mean(0), y[tr].mean()
            for j, w in enumerate(_ridge_solve(xs[tr] - xm, y[tr] - ym, alphas)):
                sse[j] += float(np.sum(((xs[va] - xm) @ w + ym - y[va]) ** 2))
        best = int(np.argmin(sse))
    else:  # one training episode: nothing to cross-validate on; a mild penalty
        best = len(alphas) // 2
    w = _ridge_solve(xs - xs.mean(0), y - y.mean(), [alphas[best]])[0]    # standardised units
    coef = w / sd                                                          # raw latent units
    intercept = float(y.mean() - mu @ coef)
    return {"coef": coef, "intercept": intercept, "alpha": float(alphas[best]),
            "relative_alpha": float(RELATIVE_ALPHAS[best])}


def fit_probes(latents: np.ndarray, targets: dict[str, np.ndarray], episode_index: np.ndarray,
               holdout: list[int]) -> dict[str, dict]:
    """A ridge probe per target: fit on the rows of episodes not in `holdout`, R² on the rows of `holdout`."""
    hold = np.isin(episode_index, holdout)
    if not hold.any() or hold.all():
        raise ContractError("the probe needs frames of both training and holdout episodes")
    out = {}
    for name, y in targets.items():
        y = np.asarray(y, np.float64)
        fit = fit_ridge(latents[~hold], y[~hold], episode_index[~hold])
        pred_tr = latents[~hold] @ fit["coef"] + fit["intercept"]
        pred = latents[hold] @ fit["coef"] + fit["intercept"]
        out[name] = {"r2_holdout": r2_score(y[hold], pred), "r2_train": r2_score(y[~hold], pred_tr),
                     "target_mean": float(y.mean()), "target_std": float(y.std()),
                     "alpha": fit["alpha"], "relative_alpha": fit["relative_alpha"],
                     "intercept": fit["intercept"], "coef": [float(c) for c in fit["coef"]]}
    return out


# ---- the verb's work -------------------------------------------------------------------------

def read(root, columns):
    return read_columns(root, columns)


def probe_dataset(dataset: str, holdout_fraction: float = 0.2, seed: int = 0, max_episodes: int | None = None,
                  progress: bool = True) -> dict:
    """Probe a latent dataset (id or folder): targets, episode split, one ridge per quantity, R² on holdout."""

    src = resolve_dataset(dataset)
    features = dataset_features(src.root)
    check_latent_features(features, f"dataset {src.repo_id}")
    meta = read_ldt_meta(src.root)
    has_state = STATE_KEY in features
    cols = read(src.root, [LATENT_KEY, "action", "next.reward", "seed", "episode_index", "frame_index",
                            *([STATE_KEY] if has_state else [])])
    ep = cols["episode_index"].astype(np.int64)
    change = np.flatnonzero(np.diff(ep)) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [len(ep)]])
    if max_episodes is not None:
        starts, ends = starts[:max_episodes], ends[:max_episodes]
        cols = {k: v[:ends[-1]] for k, v in cols.items()}
        ep = ep[:ends[-1]]
    episodes = [int(e) for e in ep[starts]]
    if len(episodes) < 2:
        raise ContractError(f"dataset {src.repo_id}: {len(episodes)} episode(s); the probe needs at least 2 "
                            "(training and holdout episodes)")
    targets = replay_quantities(cols["seed"], cols["action"].astype(np.float32), cols["next.reward"],
                                starts, ends, renderer=renderer_of_meta(meta), progress=progress)
    source = {q: "replay" for q in QUANTITIES}
    if has_state:
        names = features[STATE_KEY].get("names") or TELEMETRY_NAMES
        replay_gap = {}
        for q in TELEMETRY_QUANTITIES:
            stored = cols[STATE_KEY][:, list(names).index(q)].astype(np.float32)
            replay_gap[q] = float(np.max(np.abs(stored - targets[q])))  # 0 when replay and recording agree
            targets[q] = stored
            source[q] = STATE_KEY
    train_pos, hold_pos = split_episodes(len(episodes), holdout_fraction, seed)
    holdout = [episodes[i] for i in hold_pos]
    z = cols[LATENT_KEY].astype(np.float64)
    probes = fit_probes(z, targets, ep, holdout)
    # Off the road (or during the opening zoom) the track may be out of view: the pose is then not in the
    # frame at all. The same probes refit on the frames where it is show what the latent keeps of it.
    on_road = on_road_mask(targets["lateral_offset"], cols["frame_index"])
    on = fit_probes(z[on_road], {q: y[on_road] for q, y in targets.items()}, ep[on_road], holdout) \
        if np.isin(ep[on_road], holdout).any() and not np.isin(ep[on_road], holdout).all() else {}
    for q in probes:
        probes[q]["source"] = source[q]
        probes[q]["r2_holdout_on_road"] = on[q]["r2_holdout"] if q in on else None
    return {"dataset": {"repo_id": src.repo_id, "revision": src.revision}, "encoder": meta.get("encoder", {}),
            "latent_dim": int(cols[LATENT_KEY].shape[1]), "frames": int(len(ep)), "episodes": len(episodes),
            "holdout_episodes": holdout, "holdout_fraction": holdout_fraction, "seed": seed,
            "on_road_frames": int(on_road.sum()), "probes": probes,
            "replay_vs_state_max_abs": replay_gap if has_state else None,
            "_root": str(src.root)}


def write_to_card(vae_dir: Path, result: dict) -> None:
    """Store the probes beside a local VAE checkpoint and rewrite its card with the table (weights untouched)."""
    if not (vae_dir / "config.json").exists():
        raise UsageError(f"--write-card: {vae_dir} is not a local checkpoint folder (no config.json)")
    slim = {k: v for k, v in result.items() if k != "_root"}
    slim["probes"] = {q: {k: v for k, v in p.items() if k != "coef"} for q, p in result["probes"].items()}
    metrics_path = vae_dir / "metrics.json"
    if not metrics_path.exists():
        raise ContractError(f"{vae_dir}: no metrics.json; only a checkpoint written by train-vae has a card to refresh")
    atomic_write_text(vae_dir / PROBES_FILE, json.dumps(slim, indent=1) + "\n")
    from ldt.models.vae import VAEGANConfig  # lazy: torch, only for --write-card

    # the card is rewritten from what the checkpoint holds: config.json, metrics.json and now probes.json
    write_vae_card(vae_dir, VAEGANConfig(**read_json(vae_dir / "config.json")), read_json(metrics_path))
