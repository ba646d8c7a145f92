"""Summary statistics of evaluation returns over training seeds: mean ± std, per-seed spread, IQM with a bootstrap CI.

A method's results are a list of per-training-seed return lists (`[[r, ...] for each seed]`; a behaviour
policy, which has no training seed, is one list). Reported per method (issue 10's protocol):

| statistic | over |
|---|---|
| `mean`, `std` | every test episode of every training seed, pooled (std with ddof 0, as `ldt eval`) |
| `seed_means`, `seed_std` | each training seed's mean return, and their sample std (ddof 1; None for one seed) |
| `iqm`, `iqm_ci` | the interquartile mean of the pooled episodes (the 25% trimmed mean), and its 95% CI |

The CI is rliable's stratified bootstrap (Agarwal et al. 2021, `rliable.library.get_interval_estimates`,
percentile method), used because it installs cleanly next to ldt's pins (rliable 1.2.0). Its "runs" are the
test episodes and its strata ("tasks") the training seeds: each replicate resamples the episodes of every
seed with replacement, so the interval is the episode-sampling uncertainty of the IQM with the seed mix
held fixed; the seed-to-seed spread is `seed_std`. The bootstrap is seeded (see `iqm_ci`), so a table is
reproducible.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class Summary:
    episodes: int
    seeds: int
    mean: float
    std: float
    seed_means: tuple[float, ...]
    seed_std: float | None
    iqm: float
    iqm_ci: tuple[float, float]

    def to_dict(self) -> dict:
        return {"episodes": self.episodes, "seeds": self.seeds, "mean": self.mean, "std": self.std,
                "seed_means": list(self.seed_means), "seed_std": self.seed_std, "iqm": self.iqm,
                "iqm_ci": list(self.iqm_ci)}


def iqm(scores) -> float:
    """Interquartile mean: the mean of the middle 50% of the scores (rliable's `aggregate_iqm`)."""
    from rliable import metrics

    x = np.asarray(scores, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("iqm of no scores")
    return float(metrics.aggregate_iqm(x))


def _matrix(per_seed: list[list[float]]) -> np.ndarray:
    """(episodes, seeds): rliable's (runs, tasks) layout; every seed must have the same number of episodes."""
    lengths = {len(r) for r in per_seed}
    if not per_seed or 0 in lengths:
        raise ValueError("no returns to summarise")
    if len(lengths) != 1:
        raise ValueError(f"every training seed needs the same number of test episodes, got {sorted(lengths)}")
    return np.asarray(per_seed, dtype=np.float64).T


def iqm_ci(per_seed: list[list[float]], reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
           size: float = 0.95) -> tuple[float, float]:
    """95% stratified-bootstrap interval of the pooled IQM (episodes resampled within each training seed)."""
    from rliable import library, metrics

    scores = _matrix(per_seed)
    if scores.shape[0] < 2:  # one episode per seed: nothing to resample
        v = iqm(scores)
        return v, v
    # rliable 1.2.0's StratifiedBootstrap draws its indices from numpy's global RNG (it ignores
    # `random_state`), so the global state is seeded for the call and put back afterwards
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch deprecates the RandomState argument rliable passes on
            warnings.simplefilter("ignore", FutureWarning)
            _, intervals = library.get_interval_estimates(
                {"m": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
                confidence_interval_size=size, random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(saved)
    lo, hi = intervals["m"][:, 0]
    return float(lo), float(hi)


def summarise(per_seed: list[list[float]], reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED) -> Summary:
    """Every statistic of the table for one method (see the module docstring)."""
    scores = _matrix(per_seed)                                      # (episodes, seeds)
    pooled = scores.reshape(-1)
    seed_means = scores.mean(axis=0)
    return Summary(
        episodes=int(pooled.size), seeds=int(scores.shape[1]), mean=float(pooled.mean()), std=float(pooled.std()),
        seed_means=tuple(float(m) for m in seed_means),
        seed_std=float(seed_means.std(ddof=1)) if len(seed_means) > 1 else None,
        iqm=iqm(pooled), iqm_ci=iqm_ci(per_seed, reps=reps, seed=seed),
    )


__all__ = ["Summary", "summarise", "iqm", "iqm_ci", "BOOTSTRAP_REPS"]
