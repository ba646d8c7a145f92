"""results.md of `ldt benchmark`: the multi-seed table (ldt.benchmark.statistics), a box plot with per-seed means, the DT's target curve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.benchmark.cells import cell_slug
from ldt.benchmark.statistics import summarise

TABLE_HEADER = ("| method | kind | seeds × episodes | return mean ± std | std of seed means | IQM [95% CI] | "
                "seed means | mean / best behaviour |")


def collect_rows(out: Path, methods, facts: dict, seeds: int) -> list[dict]:
    """One row per behaviour policy and per method whose every seed has been evaluated."""
    rows = []
    for spec in facts["behaviour"]:
        path = out / "eval" / "behaviour" / f"{cell_slug(spec)}.json"
        if path.is_file():
            res = json.loads(path.read_text())
            kind = "online" if spec.split(":")[0] in ("ppo", "ppo-lstm") else "scripted"
            rows.append({"name": spec, "kind": kind, "returns": [res["returns"]], "seeds_list": [res["seeds"]]})
    for m in methods:
        paths = [out / "eval" / m.name / f"seed{s}.json" for s in range(seeds)]
        if all(p.is_file() for p in paths):
            res = [json.loads(p.read_text()) for p in paths]
            rows.append({"name": m.name, "kind": "offline", "returns": [r["returns"] for r in res],
                         "seeds_list": [r["seeds"] for r in res], "steps": None,
                         "target": res[0].get("target_return")})
    for r in rows:
        r["summary"] = summarise(r["returns"])
    return rows


def table_lines(rows: list[dict]) -> list[str]:
    behaviour = [r["summary"].mean for r in rows if r["kind"] != "offline"]
    best = max(behaviour) if behaviour else None
    lines = [TABLE_HEADER, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["summary"]
        seed_std = f"{s.seed_std:.1f}" if s.seed_std is not None else "–"
        means = ", ".join(f"{m:.0f}" for m in s.seed_means)
        ratio = f"{s.mean / best:.2f}" if best and best > 0 else "–"
        lines.append(f"| {r['name']} | {r['kind']} | {s.seeds} × {s.episodes // s.seeds} | {s.mean:.1f} ± {s.std:.1f} | "
                     f"{seed_std} | {s.iqm:.1f} [{s.iqm_ci[0]:.1f}, {s.iqm_ci[1]:.1f}] | {means} | {ratio} |")
    return lines


def plot_box(path: Path, rows: list[dict]) -> None:
    """Returns per method (pooled over seeds), with each training seed's mean as a point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 0.6 + 0.42 * len(rows)))
    data = [np.concatenate([np.asarray(x, float) for x in r["returns"]]) for r in rows]
    ax.boxplot(data, orientation="horizontal", tick_labels=[r["name"] for r in rows], widths=0.6)
    for i, r in enumerate(rows, start=1):
        means = r["summary"].seed_means
        ax.scatter(means, np.full(len(means), i) + np.linspace(-0.12, 0.12, len(means)), color="#cc3311",
                   zorder=3, s=22, label="mean of one training seed" if i == 1 else None)
    ax.set_xlabel("episode return (test seeds)")
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title("returns per method; points: per-training-seed means", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def curve_points(out: Path, method: str) -> list[tuple[float, float, float]]:
    pts = []
    for p in sorted((out / "curve" / method).glob("target*.json")):
        res = json.loads(p.read_text())
        pts.append((float(res["target_return"]), float(res["mean"]), float(res["std"])))
    return sorted(pts)


def plot_curve(path: Path, curves: dict[str, list[tuple[float, float, float]]], best_data: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    lo = min(min(t for t, _, _ in c) for c in curves.values())
    hi = max(max(t for t, _, _ in c) for c in curves.values())
    ax.plot([lo, hi], [lo, hi], color="grey", ls="--", label="achieved = target")
    ax.axvline(best_data, color="grey", ls=":", label="best episode in the data")
    for name, pts in curves.items():
        t, m, s = map(np.asarray, zip(*pts))
        ax.errorbar(t, m, yerr=s, marker="o", capsize=3, label=f"{name} (training seed 0)")
    ax.set_xlabel("target return (conditioning)")
    ax.set_ylabel("achieved return (mean ± std)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _data_table(latent: Path) -> list[str]:
    from ldt.data.contracts import read_columns, read_ldt_meta

    cols = read_columns(latent, ["policy_index", "return_to_go", "frame_index"])
    specs = {p["index"]: p["spec"] for p in read_ldt_meta(latent).get("policies", [])}
    start = cols["frame_index"] == 0
    lines = ["| index | policy | episodes | frames | return (mean ± std) |", "|---|---|---|---|---|"]
    for idx in sorted(np.unique(cols["policy_index"]).tolist()):
        rets = cols["return_to_go"][start & (cols["policy_index"] == idx)].astype(float)
        lines.append(f"| {idx} | `{specs.get(idx, '?')}` | {len(rets)} | {int((cols['policy_index'] == idx).sum())} | "
                     f"{rets.mean():.1f} ± {rets.std():.1f} |")
    return lines


def write_results(out: Path, preset, methods, facts: dict, ledger, wall_s: float, session_s: float) -> Path:
    from ldt.benchmark.presets import method_steps

    rows = collect_rows(out, methods, facts, preset.seeds)
    lines = [f"# ldt benchmark, preset `{_preset_name(out)}`", ""]
    if rows:
        plot_box(out / "returns_box.png", rows)
    lines += ["Every row on the same test seeds (`ldt eval --seed TEST_SEED`, disjoint from the data's and the "
              "validation seeds); offline methods: the last checkpoint of each training seed, "
              f"{preset.eval_episodes} test episodes per seed, return-conditioned ones (`dt`, `dt-qdt`) at the target "
              "chosen on validation seeds (table below); behaviour policies: the same "
              f"{preset.eval_episodes} seeds. Std over all episodes (ddof 0); std of the per-seed means (ddof 1); IQM with a 95% "
              "stratified-bootstrap CI (rliable; episodes resampled within each training seed).", ""]
    lines += table_lines(rows) if rows else ["(no finished rows yet)"]
    lines += ["", f"Sample budget: {preset.epochs:g} passes over the {facts['frames']} frames for every method "
              "(steps = passes × frames / batch); training time per seed: the cells' wall time on one torch thread "
              "(≈ CPU time when the cores are not oversubscribed):", "",
              "| method | ldt command | batch | steps | train min per seed |", "|---|---|---|---|---|"]
    secs = ledger.seconds()
    for m in methods:
        verb = "train-lerobot" if getattr(m, "trainer", "ldt") == "lerobot" else "train"
        train_s = [secs[f"train/{m.name}/seed{s}"] for s in range(preset.seeds) if f"train/{m.name}/seed{s}" in secs]
        minutes = f"{np.mean(train_s) / 60:.1f} ({len(train_s)} seeds)" if train_s else "–"
        lines.append(f"| {m.name} | `{' '.join([verb, m.model, *m.flags])}` | {m.batch_size} | "
                     f"{method_steps(m, preset, facts['frames'])} | {minutes} |")
    lines += _selection_lines(out, methods, preset.seeds)
    latent = Path(facts.get("latent", ""))
    if latent.is_dir():
        lines += ["", "The data (`latent/`):", ""] + _data_table(latent)
    curves = {m.name: pts for m in methods if m.curve and (pts := curve_points(out, m.name))}
    figs = [("returns_box.png", "returns per method, per-seed means as points")] if rows else []
    if curves:
        plot_curve(out / "dt_target_curve.png", curves, facts["best_return"])
        figs.append(("dt_target_curve.png", "achieved vs target return"))
        lines += ["", "Achieved vs target return (training seed 0, "
                  f"{preset.curve_episodes} test episodes per target):", "",
                  "| method | target | achieved (mean ± std) |", "|---|---|---|"]
        for name, pts in curves.items():
            lines += [f"| {name} | {t:.0f} | {m:.1f} ± {s:.1f} |" for t, m, s in pts]
    lines += ["", "## Figures", ""] + [f"![{what}]({rel})" for rel, what in figs]
    cell_s = sum(ledger.seconds().values())
    lines += ["", f"Wall time: {wall_s / 60:.1f} min over every run of this command in `{out.name}` "
              f"({session_s / 60:.1f} min in the last); {cell_s / 60:.1f} min of cells summed "
              "(they run in parallel)."]
    path = out / "results.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _selection_lines(out: Path, methods, seeds: int) -> list[str]:
    """Each return-conditioned run's target, as `--select-target` chose it on validation seeds (its config.json)."""
    rows, episodes = [], set()
    for m in methods:
        for s in range(seeds):
            path = out / "runs" / m.name / f"seed{s}" / "config.json"
            config = json.loads(path.read_text()) if path.is_file() else {}
            if search := config.get("target_search"):
                means = ", ".join(f"{c:g}: {v:.1f}" for c, v in zip(search["candidates"], search["means"]))
                rows.append(f"| {m.name} | {s} | {means} | {config['target_return']:g} |")
                episodes.add(search["episodes"])
    if not rows:
        return []
    return ["", f"Target returns chosen on validation seeds (`ldt select-target`, {'/'.join(map(str, sorted(episodes)))} "
            "episodes per candidate, seeds disjoint from the test seeds):", "",
            "| method | training seed | validation mean per candidate target | chosen |", "|---|---|---|---|", *rows]


def _preset_name(out: Path) -> str:
    try:
        return json.loads((out / "benchmark.json").read_text())["settings"]["preset"]
    except (OSError, ValueError, KeyError):
        return "?"


__all__ = ["write_results", "collect_rows", "table_lines", "TABLE_HEADER"]
