"""Differences between two rows that count both sources of spread: which training seeds ran, and which test tracks.

A row's returns are a (training seeds × test seeds) matrix on test seeds every row shares (a behaviour policy is
one "training seed"). A bootstrap over test seeds alone treats the training seeds as fixed: with 3 seeds it called
+27.8 [−8, +61] what counting the seeds makes [−94, +120] (every paired table of ldt.benchmark.study_report uses
this one).
Here each replicate draws, with replacement, the training seeds of each row (independently: the two rows' seeds
are unrelated runs) and then the test seeds (one draw for both rows: they are paired on the track), and takes the
difference of the two means. That is the two-level (hierarchical) bootstrap of Davison & Hinkley (1997, §3.8);
neither rliable (strata held fixed) nor scipy.stats.bootstrap (one level) does it, hence the numpy below.

A family of pre-registered contrasts is corrected with Holm's step-down method (statsmodels' `multipletests`) on
the bootstrap's two-sided p-values; each contrast also gets the interval at the level its Holm step tests it at
(1 − α / (m − rank + 1)). Holm stops at the first contrast it keeps, so that one and every later one get the
level of that step: "the interval excludes 0" and "Holm rejects" then say the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REPS = 4000
CHUNK = 1000
SEED = 0
ALPHA = 0.05


@dataclass(frozen=True)
class Contrast:
    name: str
    estimate: float            # mean(a) − mean(b) over every (training seed, test seed) cell
    ci: tuple[float, float]    # two-level percentile interval at 1 − ALPHA, unadjusted
    p: float                   # two-sided bootstrap p-value of "no difference"
    p_holm: float | None = None
    ci_holm: tuple[float, float] | None = None
    seeds: tuple[int, int] = (0, 0)
    test_seeds: int = 0

    @property
    def confirmed(self) -> bool:
        return self.p_holm is not None and self.p_holm < ALPHA

    def to_dict(self) -> dict:
        return {"name": self.name, "estimate": self.estimate, "ci": list(self.ci), "p": self.p,
                "p_holm": self.p_holm, "ci_holm": list(self.ci_holm) if self.ci_holm else None,
                "confirmed": self.confirmed, "seeds": list(self.seeds), "test_seeds": self.test_seeds}


def _matrix(returns, name: str) -> np.ndarray:
    x = np.asarray(returns, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]  # a behaviour policy: one row
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"{name}: expected (training seeds, test seeds) returns, got shape {x.shape}")
    if not np.isfinite(x).all():  # a NaN fails every comparison: its p would sit at the floor, 1 / reps
        raise ValueError(f"{name}: {int((~np.isfinite(x)).sum())} returns are not finite")
    return x


def resampled_means(a, b, reps: int = REPS, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """`reps` bootstrap means (mean(a*), mean(b*)): training seeds resampled per row, test seeds jointly."""
    a, b = _matrix(a, "a"), _matrix(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"the two rows are not on the same test seeds ({a.shape[1]} vs {b.shape[1]} columns)")
    rng = np.random.default_rng(seed)
    n_test, ma, mb = a.shape[1], [], []
    for done in range(0, reps, CHUNK):  # (chunk, seeds, tracks) gathers: ~4 MB each for 5 seeds x 100 tracks
        k = min(CHUNK, reps - done)
        cols = rng.integers(0, n_test, (k, 1, n_test))
        ra = rng.integers(0, a.shape[0], (k, a.shape[0], 1))
        rb = rng.integers(0, b.shape[0], (k, b.shape[0], 1))
        ma.append(a[ra, cols].mean(axis=(1, 2)))
        mb.append(b[rb, cols].mean(axis=(1, 2)))
    return np.concatenate(ma), np.concatenate(mb)


def replicates(a, b, reps: int = REPS, seed: int = SEED) -> np.ndarray:
    """`reps` bootstrap differences mean(a*) − mean(b*): training seeds resampled per row, test seeds jointly."""
    ma, mb = resampled_means(a, b, reps=reps, seed=seed)
    return ma - mb


def ratio(a, b, reps: int = REPS, seed: int = SEED) -> tuple[float, tuple[float, float]]:
    """mean(a) / mean(b) (b: a reference with a positive mean, e.g. the best behaviour policy) and its two-level
    percentile interval at 1 − ALPHA, from the same resampling as a difference."""
    am, bm = _matrix(a, "a"), _matrix(b, "b")
    if bm.mean() <= 0:
        raise ValueError(f"a ratio needs a reference with a positive mean (got {bm.mean():.1f})")
    ma, mb = resampled_means(am, bm, reps=reps, seed=seed)
    return float(am.mean() / bm.mean()), _interval(ma / mb, 1 - ALPHA)


def _interval(draws: np.ndarray, level: float) -> tuple[float, float]:
    lo, hi = np.quantile(draws, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def _p_value(draws: np.ndarray) -> float:
    """Two-sided: twice the share of replicates on the far side of 0 (at most 1; 1/reps at least)."""
    tail = min(np.mean(draws <= 0), np.mean(draws >= 0))
    return float(min(1.0, max(2 * tail, 1.0 / len(draws))))


def contrast(name: str, a, b, reps: int = REPS, seed: int = SEED) -> tuple[Contrast, np.ndarray]:
    am, bm = _matrix(a, "a"), _matrix(b, "b")
    draws = replicates(am, bm, reps=reps, seed=seed)
    c = Contrast(name=name, estimate=float(am.mean() - bm.mean()), ci=_interval(draws, 1 - ALPHA),
                 p=_p_value(draws), seeds=(am.shape[0], bm.shape[0]), test_seeds=am.shape[1])
    return c, draws


def holm_family(pairs: dict[str, tuple], reps: int = REPS, seed: int = SEED) -> list[Contrast]:
    """Every contrast of a pre-registered family {name: (a, b)}, Holm-corrected together."""
    from statsmodels.stats.multitest import multipletests

    done = [contrast(name, a, b, reps=reps, seed=seed + i) for i, (name, (a, b)) in enumerate(pairs.items())]
    if not done:
        return []
    ps = np.array([c.p for c, _ in done])
    _, adjusted, _, _ = multipletests(ps, alpha=ALPHA, method="holm")
    order = np.argsort(ps, kind="stable")
    m = len(done)
    # Holm tests the r-th smallest p (r from 0) at α / (m − r) and stops at the first it keeps (rank `stop`):
    # the later ones are never tested, and get that step's level, so an interval of theirs cannot exclude 0
    kept = [r for r, i in enumerate(order) if not adjusted[i] < ALPHA]
    stop = kept[0] if kept else m
    out = []
    for rank_of, (c, draws) in zip(np.argsort(order, kind="stable"), done):
        level = 1 - ALPHA / (m - min(int(rank_of), stop))
        out.append(Contrast(**{**c.__dict__, "p_holm": float(adjusted[len(out)]),
                               "ci_holm": _interval(draws, level)}))
    return out


__all__ = ["Contrast", "contrast", "holm_family", "ratio", "replicates", "resampled_means", "ALPHA", "REPS"]
