"""The parts of a study's results.md that its preregistration fixes: the registered contrasts (two-level bootstrap,
Holm-corrected, on the registered draw only) and the test-set learning curves of the `curve_tests` rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.benchmark.contrasts import holm_family
from ldt.benchmark.figures import axes, save
from ldt.benchmark.preregistration import BEST
from ldt.benchmark.study import curve_path
from ldt.training.snapshots import snapshot_steps


def on_draw(returns: list[list[float]], seeds_list: list[list[int]], n: int) -> dict[int, list[float]]:
    """{test seed: [return of each training seed]} over the first `n` test seeds of each training seed (the
    registered draw; a second draw, if any, is left out), only seeds every training seed ran."""
    by_seed: dict[int, list[float]] = {}
    for seeds, rets in zip(seeds_list, returns):
        for s, r in list(zip(seeds, rets))[:n]:
            by_seed.setdefault(int(s), []).append(float(r))
    return {s: v for s, v in by_seed.items() if len(v) == len(returns)}


def _side(name: str, rows: dict[str, dict], best: dict | None, n: int) -> dict[int, list[float]] | None:
    if name == BEST:
        return on_draw([best["returns"]], [best["seeds"]], n) if best else None
    r = rows.get(name)
    return on_draw(r["returns"], r["seeds_list"], n) if r else None


def registered_lines(study, rows: list[dict], best: dict | None, registered) -> list[str]:
    """The pre-registered contrasts as the section results.md leads with; `registered` is (Preregistration,
    standing) from ldt.benchmark.preregistration, or None (the study registered nothing)."""
    if registered is None:
        return []
    reg, standing = registered
    by_name = {r["name"]: r for r in rows}
    seeds = {m.name: m.seeds for m in study.methods}
    pairs, pending, complete = {}, [], True
    for name, a, b in reg.contrasts:
        ma, mb = _side(a, by_name, best, reg.test_episodes), _side(b, by_name, best, reg.test_episodes)
        common = sorted(set(ma or {}) & set(mb or {}))
        if len(common) < 2:
            pending.append(name)
            continue
        # every registered training seed of both rows, on every registered track: else an interim look
        complete &= len(common) == reg.test_episodes and all(
            side == BEST or len(by_name[side]["returns"]) == seeds[side] for side in (a, b))
        label = f"{name} ({a} − {b if b != BEST else best['name']})"
        pairs[label] = (np.array([ma[s] for s in common]).T, np.array([mb[s] for s in common]).T)
    complete &= not pending
    kind = "confirmatory" if standing["confirmatory"] else "exploratory"
    lines = ["## Pre-registered contrasts", "",
             f"[{reg.path.name}]({reg.path.name}): {standing['why']}, so these are **{kind}**. Each Δ is a mean over "
             f"every (training seed, test seed) cell of the registered draw ({reg.test_episodes} tracks); its CI "
             "resamples the training seeds of each row and the test seeds jointly (a two-level bootstrap); the Holm "
             "CI is at the level Holm's step-down method tests that contrast at, over the whole family (the level of the "
             "step where it stops, for a contrast after that step).", "",
             "| contrast | training seeds | test seeds | Δ | 95% CI (two-level) | Holm CI | p (Holm) | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for c in holm_family(pairs):
        if not complete:  # Holm over the finished part of the family would test each at too lenient a level
            lines.append(f"| {c.name} | {c.seeds[0]} vs {c.seeds[1]} | {c.test_seeds} | {c.estimate:+.1f} | "
                         f"[{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] | – | – | interim |")
            continue
        verdict = ("exploratory" if not standing["confirmatory"] else
                   (f"confirmed: {'>' if c.estimate > 0 else '<'} 0" if c.confirmed else "not confirmed"))
        lines.append(f"| {c.name} | {c.seeds[0]} vs {c.seeds[1]} | {c.test_seeds} | {c.estimate:+.1f} | "
                     f"[{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] | [{c.ci_holm[0]:+.1f}, {c.ci_holm[1]:+.1f}] | "
                     f"{c.p_holm:.3f} | {verdict} |")
    lines += [f"| {name} | – | – | pending | | | | |" for name in pending]
    if not complete:
        lines += ["", "Interim: not every registered row has all its training seeds on every registered track yet, "
                      "so no contrast has a verdict or a Holm interval (they are computed over the whole family, "
                      "once it is complete)."]
    return [*lines, "", "Every other comparison below is exploratory (not pre-registered).", ""]


def curve_rows(out: Path, study) -> list[dict]:
    """Per `curve_tests` row: each snapshot's mean test return per training seed (the seeds tested so far)."""
    rows = []
    for m in study.methods:
        if not (m.curve_tests and study.curve_test_episodes):
            continue
        steps, per_seed = snapshot_steps(m.steps, study.snapshots), []
        for seed in range(m.seeds):
            paths = [curve_path(out, m, study.episodes, seed, s) for s in steps]
            if all(p.is_file() for p in paths):
                per_seed.append([float(np.mean(json.loads(p.read_text())["returns"])) for p in paths])
        if per_seed:
            rows.append({"name": m.name, "steps": steps, "means": np.array(per_seed)})
    return rows


def curve_test_lines(out: Path, study, figure: Path) -> list[str]:
    """The test-set learning curves (mean ± std over training seeds at each snapshot) as a table and a figure."""
    rows = curve_rows(out, study)
    if not rows:
        return []
    fig, ax = axes()
    lines = [f"## Learning curves on the test draw (first {study.curve_test_episodes} tracks; reported, never used "
             "to choose)", "", "| method | seeds | " + " | ".join(f"{s} updates" for s in rows[0]["steps"]) + " |",
             "|---|---|" + "---|" * len(rows[0]["steps"])]
    for r in rows:
        mean, sd = r["means"].mean(0), r["means"].std(0, ddof=1) if len(r["means"]) > 1 else np.zeros(len(r["steps"]))
        ax.plot(r["steps"], mean, marker="o", label=f"{r['name']} ({len(r['means'])} seeds)")
        ax.fill_between(r["steps"], mean - sd, mean + sd, alpha=0.2)
        lines.append(f"| {r['name']} | {len(r['means'])} | " + " | ".join(f"{m:.1f} ± {s:.1f}" for m, s in zip(mean, sd))
                     + " |")
    ax.set_xscale("log")
    save(fig, ax, figure, "updates", "mean test return (± std over training seeds)")
    return [*lines, "", f"![test-set learning curves](figures/{figure.name})", ""]


__all__ = ["registered_lines", "curve_test_lines", "curve_rows", "on_draw"]
