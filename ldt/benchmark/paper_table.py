"""The seed paper's Table 3 beside a study's rows, like for like: the best behaviour policy, a DT and a BC on the
whole mixture, each as a return and a ratio to the best behaviour policy; ldt's ratios with two-level bootstrap
CIs (ldt.benchmark.contrasts), and the rows the paper has no counterpart for (filtered data) in their own block.
A study asks for it with `paper_table = ["DT ROW", "BC ROW", FILTERED ROWS...]` in its file."""

from __future__ import annotations

import numpy as np

from ldt.benchmark.contrasts import contrast, ratio
from ldt.benchmark.prereg_report import on_draw

# Table 3 of the seed paper (CarRacing-v2; its Table 2 for the other behaviour policies): mean ± std of the return
PAPER_BEST = ("PPO-LSTM 1 (online)", 545.77, 127.44)
PAPER_DT = ("Latent Decision Transformer", 432.97, 60.47)
PAPER_BC = ("Behavioral Cloning", -52.69, 13.26)
PAPER_MIXTURE = "PPO-LSTM 1 and 2, PPO 1 and 2 (545.8 to -93.7)"
PAPER_BUDGET = "~10 epochs over its 303 episodes (4 hours on one GPU), one run"


def _on_best(row: dict, best: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(training seeds × tracks) of `row` and (1 × tracks) of `best` on the registered draw's tracks both ran."""
    mine, ref = on_draw(row["returns"], row["seeds_list"], n), on_draw([best["returns"]], [best["seeds"]], n)
    common = sorted(set(mine) & set(ref))
    if not common:
        return np.zeros((len(row["returns"]), 0)), np.zeros((1, 0))
    return np.array([mine[s] for s in common]).T, np.array([ref[s] for s in common]).T


def _ldt_cells(name: str, row: dict | None, best: dict, n: int) -> str:
    """Three cells: the row's name, its return (training seeds × tracks), its ratio to `best` with a CI."""
    a, b = _on_best(row, best, n) if row is not None else (None, None)
    if a is None or a.shape[1] < 2:
        return f"{name} | pending | –"
    r, (lo, hi) = ratio(a, b)
    return f"{name} | {a.mean():.1f} ± {a.std(ddof=1):.1f} ({a.shape[0]} × {a.shape[1]}) | {r:.2f} [{lo:.2f}, {hi:.2f}]"


def _difference(dt: dict | None, bc: dict | None, best: dict, n: int) -> str:
    if dt is None or bc is None:
        return "pending | –"
    (a, _), (b, _) = _on_best(dt, best, n), _on_best(bc, best, n)
    if a.shape[1] != b.shape[1] or a.shape[1] < 2:
        return "pending | –"
    c, _ = contrast("DT − BC", a, b)
    return f"{c.estimate:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] (two-level) | –"


def paper_lines(study, rows: list[dict], behaviour: list[dict], best: dict | None, frames: int | None) -> list[str]:
    """results.md's like-for-like table: the paper's rows beside the study's `paper_table` rows."""
    if not study.paper_table or best is None:
        return []
    by_name, n = {r["name"]: r for r in rows}, study.test_episodes
    dt_name, bc_name, *filtered = study.paper_table
    dt, bc = by_name.get(dt_name), by_name.get(bc_name)
    paper_ratio = lambda v: f"{v / PAPER_BEST[1]:.2f}"  # noqa: E731
    s = best["summary"]
    lines = ["## The paper's Table 3, like for like", "",
             "Returns as mean ± std over every test episode (ldt: training seeds × tracks of the registered draw); "
             "/ best: the ratio to the best behaviour policy of the same table, ldt's with its two-level 95% CI "
             "(training seeds, then tracks; descriptive: the registered contrasts above are the tests).", "",
             "| row | the paper | return | / best | ldt | return | / best [95% CI] |", "|---|---|---|---|---|---|---|",
             f"| best behaviour policy | {PAPER_BEST[0]} | {PAPER_BEST[1]:.1f} ± {PAPER_BEST[2]:.1f} | 1.00 | "
             f"{best['name']} | {s.mean:.1f} ± {s.std:.1f} (1 × {s.episodes}) | 1.00 |",
             f"| DT, whole mixture | {PAPER_DT[0]} | {PAPER_DT[1]:.1f} ± {PAPER_DT[2]:.1f} | "
             f"{paper_ratio(PAPER_DT[1])} | {_ldt_cells(dt_name, dt, best, n)} |",
             f"| BC, whole mixture | {PAPER_BC[0]} | {PAPER_BC[1]:.1f} ± {PAPER_BC[2]:.1f} | "
             f"{paper_ratio(PAPER_BC[1])} | {_ldt_cells(bc_name, bc, best, n)} |",
             f"| DT − BC | | {PAPER_DT[1] - PAPER_BC[1]:+.1f} | | {dt_name} − {bc_name} | "
             f"{_difference(dt, bc, best, n)} |"]
    lines += [f"| filtered data (not in the paper) | – | – | – | {_ldt_cells(f, by_name.get(f), best, n)} |"
              for f in filtered]
    means = [b["summary"].mean for b in behaviour]
    m = next((m for m in study.methods if m.name == dt_name), None)
    passes = (f" ({m.steps * m.batch_size / frames:.1f} passes over its {frames:,} frames)"
              if m is not None and frames else "")
    budget = (f"{m.steps:,} × {m.batch_size} updates{passes}, {m.seeds} training seeds, {n} test tracks each"
              if m is not None else "")
    lines += ["", f"What differs: the paper's mixture is its online policies {PAPER_MIXTURE}, its best PPO-LSTM 1; "
                  f"here it is {', '.join(b['name'] for b in behaviour)} ({max(means):.1f} to {min(means):.1f} on "
                  f"this draw), its best {best['name']}. The paper trained {PAPER_BUDGET}; here {budget}.", ""]
    return lines


__all__ = ["paper_lines", "PAPER_BEST", "PAPER_DT", "PAPER_BC"]
