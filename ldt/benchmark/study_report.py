"""results.md of a study (ldt.benchmark.study): the full size's table with paired differences, the data-scaling
curve, the validation learning curves, and CPU-seconds per cell beside the estimate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.benchmark.imagination import imagination_lines
from ldt.benchmark.study import StudyPreset, behaviour_path, eval_path, more_path, run_dir
from ldt.benchmark.figures import axes as _axes
from ldt.benchmark.figures import save as _save
from ldt.benchmark.paper_table import paper_lines
from ldt.benchmark.prereg_report import curve_test_lines, registered_lines
from ldt.benchmark.statistics import summarise


def by_test_seed(seeds_list: list[list[int]], returns: list[list[float]]) -> dict[int, list[float]]:
    """Each test seed's returns, one per training seed that ran it (rows list their seeds in any order)."""
    out: dict[int, list[float]] = {}
    for seeds, rets in zip(seeds_list, returns):
        for seed, ret in zip(seeds, rets):
            out.setdefault(int(seed), []).append(float(ret))
    return out


def paired_difference(per_seed: list[list[float]], seeds_list: list[list[int]], ref: dict) -> dict:
    """Mean over the test seeds both ran of (the method's return, averaged over its training seeds) − the
    reference's on the same seed, with a 95% two-level bootstrap CI (ldt.benchmark.contrasts: each row's training
    seeds resampled, then the test seeds jointly), so a row's few training seeds are not read as fixed. `ref`: a
    behaviour row (one return per test seed) or as_reference's method row (its training seeds in "per_seed")."""
    from ldt.benchmark.contrasts import contrast

    theirs = [dict(zip(map(int, ref["seeds"]), r)) for r in ref.get("per_seed") or [ref["returns"]]]
    mine = [dict(zip(map(int, s), r)) for s, r in zip(seeds_list, per_seed)]
    common = [int(s) for s in seeds_list[0] if int(s) in theirs[0] and all(int(s) in m for m in mine)]
    if len(common) < 3:
        return {"n": len(common), "mean": float("nan"), "ci": (float("nan"), float("nan")), "ref_mean": float("nan")}
    a = [[m[s] for s in common] for m in mine]
    b = [[t[s] for s in common] for t in theirs]
    c, _ = contrast("paired", a, b)
    # the reference on the same seeds: a fair ratio
    return {"n": len(common), "mean": c.estimate, "ci": c.ci, "ref_mean": float(np.mean(b))}


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _with_more(res: dict, more: dict | None) -> dict:
    return {**res, "seeds": [*res["seeds"], *more["seeds"]], "returns": [*res["returns"], *more["returns"]]} \
        if more else res


def read_tests(out: Path, path: Path) -> dict | None:
    """An eval JSON, its `more_test_episodes` (OUT/eval-more) appended where they have run: one row of tests."""
    res = _read(path)
    return _with_more(res, _read(more_path(path, out))) if res else None


def row_tests(out: Path, paths: list[Path]) -> list[dict] | None:
    """One row's tests, a file per training seed (None until every seed is tested): each with its second draw
    (OUT/eval-more) only once every seed has one, so a row's seeds always cover the same test seeds."""
    first = [_read(p) for p in paths]
    if not all(first):
        return None
    more = [_read(more_path(p, out)) for p in paths]
    return [_with_more(f, m) for f, m in zip(first, more)] if all(more) else first


def behaviour_rows(out: Path, specs: list[str]) -> list[dict]:
    rows = []
    for spec in specs:
        res = read_tests(out, behaviour_path(out, spec))
        if res:
            # a checkpoint spec named by its place in OUT, not the absolute path
            rows.append({"name": spec.replace(f"{Path(out).resolve()}/", ""), "returns": res["returns"], "seeds": res["seeds"],
                         "summary": summarise([res["returns"]])})
    return rows


def method_row(out: Path, study: StudyPreset, m, size: int, ledger_cpu: dict[str, float]) -> dict | None:
    """A method's finished seeds at one size: returns, seeds, chosen snapshots, CPU-seconds of its cells."""
    seeds = range(study.seeds_at(m, size))
    evals = row_tests(out, [eval_path(out, m, size, s) for s in seeds])
    if evals is None:
        return None
    curves = [_read(run_dir(out, m, size, s) / "validation.json") or {} for s in seeds]
    tag = f"/{m.name}/e{size}/"  # whole path parts: dt's cells are not dt-qdt's
    cpu = sum(v for k, v in ledger_cpu.items() if tag in f"/{k}/")
    return {"name": m.name, "size": size, "returns": [e["returns"] for e in evals],
            "seeds_list": [e["seeds"] for e in evals], "summary": summarise([e["returns"] for e in evals]),
            "chosen": [c.get("chosen_step") for c in curves], "rising": [c.get("rising") for c in curves],
            "curves": curves, "cpu_s": cpu, "steps": m.steps, "batch": m.batch_size,
            "targets": [e.get("target_return") for e in evals]}


def headline_lines(rows: list[dict], behaviour: list[dict], best: dict | None) -> list[str]:
    lines = ["| method | seeds × episodes | return mean ± std | IQM [95% CI] | seed means | "
             f"Δ vs {best['name'] if best else 'best behaviour'} [95% CI], paired | / best | chosen updates "
             "(of max) | CPU-h |", "|---|---|---|---|---|---|---|---|---|"]
    for r in behaviour:
        s = r["summary"]
        lines.append(f"| {r['name']} (behaviour) | 1 × {s.episodes} | {s.mean:.1f} ± {s.std:.1f} | {s.iqm:.1f} "
                     f"[{s.iqm_ci[0]:.1f}, {s.iqm_ci[1]:.1f}] | – | – | "
                     f"{s.mean / best['summary'].mean:.2f} | – | – |")
    for r in rows:
        s = r["summary"]
        diff = paired_difference(r["returns"], r["seeds_list"], best) if best else None
        # the CI's half-width beside it: how far the test seeds resolve the question
        dtxt = (f"{diff['mean']:+.1f} [{diff['ci'][0]:+.1f}, {diff['ci'][1]:+.1f}] "
                f"(±{(diff['ci'][1] - diff['ci'][0]) / 2:.0f})" if diff else "–")
        # on the seeds both ran (a row tested on the first draw only vs a best policy tested on both)
        ratio = (f"{1 + diff['mean'] / diff['ref_mean']:.2f}" if diff and diff["ref_mean"] > 0 else "–")
        chosen = ", ".join(f"{c}{'↑' if up else ''}" for c, up in zip(r["chosen"], r["rising"]))
        lines.append(f"| {r['name']} | {s.seeds} × {s.episodes // s.seeds} | {s.mean:.1f} ± {s.std:.1f} | "
                     f"{s.iqm:.1f} [{s.iqm_ci[0]:.1f}, {s.iqm_ci[1]:.1f}] | "
                     f"{', '.join(f'{x:.0f}' for x in s.seed_means)} | {dtxt} | {ratio} | {chosen} (of {r['steps']}) | "
                     f"{r['cpu_s'] / 3600:.2f} |")
    return lines


def on_seeds(row: dict, seeds: list[int]) -> dict:
    """A method row restricted to the test seeds `seeds` (every training seed's returns on them, in that order)."""
    per = [dict(zip(map(int, s), r)) for s, r in zip(row["seeds_list"], row["returns"])]
    returns = [[p[k] for k in seeds] for p in per]
    return {**row, "seeds_list": [list(seeds)] * len(per), "returns": returns, "summary": summarise(returns)}


def scaling_rows(rows: list[dict], names: list[str], best: dict | None) -> tuple[list[dict], list[int]]:
    """The curve's rows (methods `names`, at every size they finished) on the test seeds all of them and the best
    behaviour policy ran: the smaller sizes' first `scaling_test_episodes`. CarRacing's tracks differ in difficulty,
    so points tested on different seeds would not be comparable."""
    curve = [r for r in rows if r["name"] in names]
    if not curve:
        return [], []
    common = set.intersection(*(set(map(int, s)) for r in curve for s in r["seeds_list"]))
    if best:
        common &= set(map(int, best["seeds"]))
    seeds = [int(s) for s in curve[0]["seeds_list"][0] if int(s) in common]
    return ([on_seeds(r, seeds) for r in curve], seeds) if seeds else ([], seeds)


def plot_scaling(path: Path, curve: list[dict], best: dict | None, seeds: list[int]) -> None:
    """Return vs episodes on the shared test seeds: each method's mean over training seeds, band = std of the seed
    means; the best behaviour policy's mean on the same seeds."""
    fig, ax = _axes()
    for name in dict.fromkeys(r["name"] for r in curve):
        pts = sorted((r["size"], r["summary"]) for r in curve if r["name"] == name)
        x = [p[0] for p in pts]
        y = np.array([p[1].mean for p in pts])
        band = np.array([p[1].seed_std or 0.0 for p in pts])
        ax.plot(x, y, marker="o", label=name)
        ax.fill_between(x, y - band, y + band, alpha=0.15)
    if best and seeds:
        ref = dict(zip(map(int, best["seeds"]), best["returns"]))
        ax.axhline(float(np.mean([ref[s] for s in seeds])), color="k", ls="--", lw=1,
                   label=f"{best['name']} (best behaviour)")
    _save(fig, ax, path, "episodes in the dataset", f"test return on {len(seeds)} shared test seeds")


def plot_learning_curves(path: Path, rows: list[dict]) -> None:
    """Validation return vs updates at the snapshots, one line per method, band = std over training seeds."""
    fig, ax = _axes()
    for r in rows:
        curves = [c for c in r["curves"] if c.get("steps")]
        if not curves or any(c["steps"] != curves[0]["steps"] for c in curves):
            continue
        x = np.array(curves[0]["steps"], float) * r["batch"]
        y = np.array([c["means"] for c in curves], float)
        ax.plot(x, y.mean(0), marker=".", label=r["name"])
        if len(curves) > 1:
            ax.fill_between(x, y.mean(0) - y.std(0, ddof=1), y.mean(0) + y.std(0, ddof=1), alpha=0.15)
    ax.set_xscale("log")
    _save(fig, ax, path, "samples seen (updates × batch)", "validation return (mean over seeds)")


def _pooled(r: dict) -> np.ndarray:
    return np.concatenate([np.asarray(x, float) for x in r["returns"]]) if "seeds_list" in r else np.asarray(
        r["returns"], float)


def plot_return_distributions(path: Path, rows: list[dict], behaviour: list[dict]) -> None:
    """Every test episode's return per row (training seeds pooled): a box and the points, the rows top to bottom."""
    fig, ax = _axes()
    shown = [*behaviour, *rows][::-1]
    data = [_pooled(r) for r in shown]
    ax.boxplot(data, orientation="horizontal", widths=0.5, showfliers=False)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        ax.scatter(d, i + rng.uniform(-0.18, 0.18, len(d)), s=5, alpha=0.5)
    ax.set_yticks(range(1, len(shown) + 1), [r["name"] for r in shown], fontsize=7)
    _save(fig, ax, path, "test return (one point per episode)", "")


def best_behaviour(behaviour: list[dict]) -> dict | None:
    """The behaviour row with the highest mean test return: the bar every method is paired against."""
    return max(behaviour, key=lambda r: float(np.mean(_pooled(r)))) if behaviour else None


def failure_cut(best: dict) -> float:
    """A failed episode returns less than half the best behaviour policy's median test return."""
    return 0.5 * float(np.median(_pooled(best)))


def distribution_lines(rows: list[dict], behaviour: list[dict], best: dict | None) -> list[str]:
    """Quantiles of each row's test returns, and its failures: episodes below half the best behaviour policy's
    median (a mean hides whether a policy drives every track half as well or half the tracks as well)."""
    if not best:
        return []
    cut = failure_cut(best)
    lines = [f"Failures: test episodes below half the median of `{best['name']}` ({cut:.0f}).", "",
             "| row | episodes | P10 | median | P90 | failures | mean of the rest |", "|---|---|---|---|---|---|---|"]
    for r in [*behaviour, *rows]:
        d = _pooled(r)
        rest = d[d >= cut]
        q10, q50, q90 = np.percentile(d, [10, 50, 90])
        lines.append(f"| {r['name']} | {len(d)} | {q10:.0f} | {q50:.0f} | {q90:.0f} | {np.mean(d < cut):.0%} | "
                     f"{f'{rest.mean():.1f}' if len(rest) else '–'} |")
    return lines


def as_reference(row: dict) -> dict:
    """A method row as a paired reference: its return on each test seed, averaged over its training seeds."""
    by_seed = by_test_seed(row["seeds_list"], row["returns"])
    full = [s for s, v in by_seed.items() if len(v) == len(row["returns"])]
    per = [dict(zip(map(int, s), r)) for s, r in zip(row["seeds_list"], row["returns"])]
    return {"name": row["name"], "seeds": full, "returns": [float(np.mean(by_seed[s])) for s in full],
            "per_seed": [[p[s] for s in full] for p in per]}  # its training seeds, for the two-level bootstrap


def versus_lines(rows: list[dict], ref_names: tuple[str, ...] = ("bc-10%",)) -> list[str]:
    """Every row's paired difference to each of a few method rows, one column each: filtered BC (the row a DT
    should match or beat) and a LeRobot pixel policy (does the latent space help against learning from pixels?)."""
    refs = [r for name in ref_names for r in rows if r["name"] == name]
    if not refs:
        return []
    bases = [as_reference(r) for r in refs]
    names = ", ".join(f"`{r['name']}`" for r in refs)
    lines = [f"Paired against {names} (each test seed's mean over training seeds minus the reference's on the same "
             "seed, 95% two-level CI; n: the test seeds both ran):", "",
             "| method | " + " | ".join(f"Δ vs {r['name']} [95% CI] (n)" for r in refs) + " |",
             "|---|" + "---|" * len(refs)]
    for r in rows:
        cells = []
        for ref, base in zip(refs, bases):
            d = paired_difference(r["returns"], r["seeds_list"], base) if r is not ref else None
            cells.append(f"{d['mean']:+.1f} [{d['ci'][0]:+.1f}, {d['ci'][1]:+.1f}] ({d['n']})" if d else "–")
        lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    return lines


def _first_seeds(row: dict, n: int) -> dict:
    return {**row, "returns": row["returns"][:n], "seeds_list": row["seeds_list"][:n]}


def _stack_of(name: str) -> tuple[str, int] | None:
    """`iql-k20` -> ("iql", 20): a peer row named by its history length K (ldt's `--context` / `--stack`)."""
    base, _, k = name.rpartition("-k")
    return (base, int(k)) if base and k.isdigit() else None


def history_lines(rows: list[dict]) -> list[str]:
    """What the history changes, per peer: its K = 1 row against the same peer with the longest stack, on the
    training seeds both ran (each test seed's mean over them), paired on the test seeds both ran. Both train on the
    same data with the same budget, so the difference is the input alone."""
    by = {(st[0], st[1]): r for r in rows if (st := _stack_of(r["name"]))}
    lines = ["| peer | training seeds (each K) | K = 1 | K | Δ (K − 1) [95% CI] (test seeds), paired |",
             "|---|---|---|---|---|"]
    for (base, k1), one in by.items():
        longest = max((k for b, k in by if b == base and k > 1), default=None)
        if k1 != 1 or longest is None:
            continue
        many = by[(base, longest)]
        n = min(len(one["returns"]), len(many["returns"]))  # training seeds 0..n-1 of each K
        k, k1_row = _first_seeds(many, n), _first_seeds(one, n)
        d = paired_difference(k["returns"], k["seeds_list"], as_reference(k1_row))
        # both means on the paired seeds: K = 1's there, and K's = K = 1's + the mean difference
        lines.append(f"| {base} | {n} | {d['ref_mean']:.1f} | K = {longest}: {d['ref_mean'] + d['mean']:.1f} | "
                     f"{d['mean']:+.1f} [{d['ci'][0]:+.1f}, {d['ci'][1]:+.1f}] ({d['n']}) |")
    return lines if len(lines) > 2 else []


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def selection_lines(rows: list[dict], val_episodes: int) -> list[str]:
    """Validation at the chosen snapshot beside the test return of the same checkpoints: how optimistic the choice
    on a few validation episodes was (the best of several noisy means is biased upwards)."""
    lines = [f"| method | validation mean at the chosen snapshots ({val_episodes} episodes each) | test mean | "
             "test − validation |", "|---|---|---|---|"]
    for r in rows:
        vals = [c["means"][c["steps"].index(c["chosen_step"])] for c in r["curves"] if c.get("chosen_step")]
        if len(vals) != len(r["curves"]):
            continue
        val, test = float(np.mean(vals)), r["summary"].mean
        lines.append(f"| {r['name']} | {val:.1f} | {test:.1f} | {test - val:+.1f} |")
    return lines


def scaling_lines(curve: list[dict], sizes: list[int], best: dict | None, seeds: list[int]) -> list[str]:
    """Per method and size: mean ± std over training seeds on the shared test seeds, and the paired difference to
    the best behaviour policy on them with its 95% CI."""
    if not curve:
        return ["(no method has finished more than one size yet)"]
    ref = dict(zip(map(int, best["seeds"]), best["returns"])) if best else {}
    lines = [f"On the {len(seeds)} test seeds every point shares"
             + (f" ({best['name']}, the best behaviour policy: {np.mean([ref[s] for s in seeds]):.1f} on them)"
                if best else "") + "; Δ: paired, [95% CI].", "",
             "| method | " + " | ".join(f"{s} episodes" for s in sizes) + " |", "|---|" + "---|" * len(sizes)]
    for name in dict.fromkeys(r["name"] for r in curve):
        cells = []
        for size in sizes:
            r = next((r for r in curve if r["name"] == name and r["size"] == size), None)
            if r is None:
                cells.append("–")
                continue
            s = r["summary"]
            d = paired_difference(r["returns"], r["seeds_list"], best) if best else None
            cells.append(f"{s.mean:.1f} ± {s.seed_std or 0:.1f} ({_seeds(s.seeds)})"
                         + (f", Δ {d['mean']:+.0f} [{d['ci'][0]:+.0f}, {d['ci'][1]:+.0f}]" if d and d["n"] >= 3
                            else ""))  # fewer seeds: no CI (the tiny study)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def cpu_lines(ledger_cpu: dict[str, float], estimates: dict[str, float]) -> list[str]:
    """Per stage: the finished cells' recorded CPU-seconds beside what the estimate said for those same cells."""
    lines = ["| stage | cells finished | estimated CPU-h (those cells) | actual CPU-h | actual / estimated |",
             "|---|---|---|---|---|"]
    for stage in ("train", "select", "target", "eval", "eval/behaviour", "more", "more/behaviour", "curve", "subset",
                  "relabel", "world", "imagine", "data"):
        done = [c for c in ledger_cpu if c.startswith(stage + "/") or c == stage]
        if stage in ("eval", "more"):
            done = [c for c in done if not c.startswith(f"{stage}/behaviour/")]
        if not done:
            continue
        est = [estimates[c] for c in done if c in estimates]
        actual = sum(ledger_cpu[c] for c in done) / 3600
        if est and len(est) == len(done):
            lines.append(f"| {stage} | {len(done)} | {sum(est) / 3600:.2f} | {actual:.2f} | "
                         f"{actual / max(sum(est) / 3600, 1e-9):.2f} |")
        else:
            lines.append(f"| {stage} | {len(done)} | – | {actual:.2f} | – |")
    return lines


def write_study_results(out: Path, study: StudyPreset, facts: dict, ledger_cpu: dict[str, float],
                        estimate: dict | None = None, name: str | None = None,
                        estimates: dict[str, float] | None = None, registered=None) -> Path:
    """OUT/results.md and its figures from every finished cell (a partial study gives a partial table)."""
    behaviour = behaviour_rows(out, facts["behaviour"])
    best = best_behaviour(behaviour)
    rows = [r for m in study.methods for size in study.sizes_of(m) if (r := method_row(out, study, m, size, ledger_cpu))]
    full = [r for r in rows if r["size"] == study.episodes]
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    curve, shared = scaling_rows(rows, [m.name for m in study.methods if len(study.sizes_of(m)) > 1], best)
    plot_scaling(figs / "data_scaling.png", curve, best, shared)
    plot_learning_curves(figs / "learning_curves.png", full)
    plot_return_distributions(figs / "returns.png", full, behaviour)
    lines = [f"# ldt benchmark, preset `{name or study.name}` ({study.episodes} episodes)", "",
             f"Test: {study.test_episodes} episodes per training seed on seeds shared by every row (paired)"
             + (f", {study.test_episodes + study.more_test_episodes} for the headline rows and the behaviour rows "
                f"once their second draw of {study.more_test_episodes} has run (a row is paired with the best "
                "behaviour policy on the seeds both ran)" if study.more_test_episodes else "")
             + f"; checkpoints chosen on {study.val_episodes} validation episodes per snapshot "
             f"({study.val_renderer} renderer); ↑: the last snapshot was chosen (the curve still rises).", "",
             *registered_lines(study, full, best, registered),
             *paper_lines(study, full, behaviour, best, facts.get("frames")),
             *headline_lines(full, behaviour, best), "",
             *versus_lines(full, (*study.versus, *(m.name for m in study.methods if m.trainer == "lerobot"))), "",
             f"## Return distributions ({study.episodes} episodes)", "",
             *distribution_lines(full, behaviour, best), "", "![returns](figures/returns.png)", "", "## Data scaling", "",
             *scaling_lines(curve, study.sizes(), best, shared), "", "![data scaling](figures/data_scaling.png)", "",
             "## Learning curves (validation)", "", "![learning curves](figures/learning_curves.png)", "",
             *selection_lines(full, study.val_episodes), "",
             *curve_test_lines(out, study, figs / "test_curves.png")]
    lines += imagination_lines(out, study)
    if history := history_lines(full):
        lines += ["## What the history changes (K = 1 vs K latents)", "", *history, ""]
    spent = sum(ledger_cpu.values()) / 3600
    lines += ["## CPU time", "", f"Cells finished: {len(ledger_cpu)}, {spent:.2f} CPU-h in all.", ""]
    if estimates:
        lines += cpu_lines(ledger_cpu, estimates)
    if estimate:
        lines += [f"Estimated before running (measured per-update and per-step costs): "
                  f"{estimate['total_cpu_h']:.1f} CPU-h in all."]
    path = out / "results.md"
    path.write_text("\n".join(lines) + "\n")
    return path


__all__ = ["paired_difference", "write_study_results", "headline_lines", "scaling_lines", "scaling_rows", "by_test_seed",
           "best_behaviour", "failure_cut", "read_tests", "row_tests", "history_lines"]
