"""Exploratory recheck of a finished study from its saved state (no cell is run): every row against the best
behaviour policy with the two-level bootstrap (training seeds and test seeds both resampled), the optimism of
checkpoint choice (chosen snapshot's validation mean minus its test mean), and each train cell's CPU record with
the cells whose record cannot be the whole run flagged.

    python scripts/study_recheck.py docs/results/paper_data/state [--episodes e303] [--contrast dt:bc] [--json out.json]

A study's own results.md holds its tests fixed on the training seeds (the paired bootstrap); this script is what
issue 37 asks of the old study: the same rows with both sources of spread. It is labelled exploratory: nothing
here was registered before the study ran.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _returns(state: Path, part: str, size: str, method: str, seed: int) -> dict[int, float]:
    out = {}
    for folder in ("eval", "eval-more"):  # the first test draw, then the second one where it ran
        f = state / folder / size / method / f"seed{seed}.json"
        if f.is_file():
            rec = json.loads(f.read_text())
            out.update({int(s): float(r) for s, r in zip(rec["seeds"], rec["returns"])})
    return out


def _behaviour(state: Path, name: str) -> dict[int, float]:
    out = {}
    for folder in ("eval", "eval-more"):
        f = state / folder / "behaviour" / name
        if f.is_file():
            rec = json.loads(f.read_text())
            out.update({int(s): float(r) for s, r in zip(rec["seeds"], rec["returns"])})
    return out


def rows(state: Path, size: str) -> dict[str, list[dict[int, float]]]:
    """{row: [{test seed: return} per training seed]}; behaviour policies as one "training seed"."""
    found: dict[str, list[dict[int, float]]] = {}
    for d in sorted((state / "eval" / size).iterdir()):
        seeds = sorted(int(p.stem[4:]) for p in d.glob("seed*.json"))
        found[d.name] = [_returns(state, "eval", size, d.name, s) for s in seeds]
    for f in sorted((state / "eval" / "behaviour").glob("*.json")):
        found[f"behaviour:{f.stem}"] = [_behaviour(state, f.name)]
    return found


def matrix(per_seed: list[dict[int, float]], tracks: list[int]) -> np.ndarray:
    return np.array([[run[t] for t in tracks] for run in per_seed])


def optimism(state: Path, size: str, method: str, seeds: int, tests: list[dict[int, float]]) -> list[float]:
    """Per training seed: the validation mean of the chosen snapshot minus its test mean (every test seed)."""
    gaps = []
    for seed in range(seeds):
        f = state / "runs" / size / method / f"seed{seed}" / "validation.json"
        if f.is_file():
            v = json.loads(f.read_text())
            gaps.append(v["scores"][str(v["chosen_step"])]["mean"] - float(np.mean(list(tests[seed].values()))))
    return gaps


def cpu_records(state: Path, size: str) -> list[dict]:
    """Each train cell's CPU-s (every attempt counted) and its CPU per update; a record far below its method's
    other seeds per update cannot be the whole run (an attempt that died before its record was written)."""
    recs = []
    for f in sorted((state / "cells").glob(f"train__*__{size}__seed*.json")):
        rec = json.loads(f.read_text())
        argv, method = rec["argv"], f.name.split("__")[1]
        steps = int(argv[argv.index("--steps") + 1]) if "--steps" in argv else None
        total = rec["cpu_seconds"] + sum(rec.get("earlier_attempts_cpu_seconds") or [])
        recs.append({"method": method, "cell": rec["cell"], "steps": steps, "cpu_seconds": round(total, 1),
                     "cpu_per_update": round(total / steps, 4) if steps else None})
    for r in recs:
        # its own method's other seeds, else the method it varies (dt-24k: dt, the same model trained longer)
        same = [p for p in recs if p["method"] == r["method"] and p is not r]
        same = same or [p for p in recs if p["method"] == r["method"].rsplit("-", 1)[0]]
        peers = [p["cpu_per_update"] for p in same if p["cpu_per_update"]]
        r["undercounted"] = bool(peers and r["cpu_per_update"] and r["cpu_per_update"] < 0.5 * min(peers))
    return recs


def main(argv: list[str] | None = None) -> int:
    from ldt.benchmark.contrasts import contrast

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("state", type=Path)
    ap.add_argument("--episodes", default="e303", help="the dataset size folder (e303, e150, e60)")
    ap.add_argument("--contrast", action="append", default=[], metavar="A:B",
                    help="also a row against another row (repeatable), e.g. dt:bc")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    found = rows(args.state, args.episodes)
    behaviour = {k: v for k, v in found.items() if k.startswith("behaviour:")}
    best_name = max(behaviour, key=lambda k: np.mean(list(behaviour[k][0].values())))
    best = behaviour[best_name][0]
    report = {"best": best_name, "rows": []}
    print(f"exploratory: every row against {best_name}, two-level bootstrap over the test seeds all of its "
          "training seeds and the best policy played")
    print("| row | training seeds | test seeds | Δ vs best | 95% CI (two-level) | optimism (val − test) |")
    print("|---|---|---|---|---|---|")
    for name, per_seed in found.items():
        if name in behaviour:
            continue
        tracks = sorted(set(best).intersection(*per_seed))
        c, _ = contrast(name, matrix(per_seed, tracks), matrix([best], tracks))
        gaps = optimism(args.state, args.episodes, name, len(per_seed), per_seed)
        report["rows"].append({**c.to_dict(), "optimism": gaps})
        gap = f"{np.mean(gaps):+.1f}" if gaps else "–"
        print(f"| {name} | {len(per_seed)} | {len(tracks)} | {c.estimate:+.1f} | [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] "
              f"| {gap} |")
    for spec in args.contrast:
        a, b = spec.split(":")
        tracks = sorted(set.intersection(*(set(r) for r in found[a] + found[b])))
        c, _ = contrast(spec, matrix(found[a], tracks), matrix(found[b], tracks))
        report["rows"].append(c.to_dict())
        print(f"{a} − {b}: {c.estimate:+.1f} [{c.ci[0]:+.1f}, {c.ci[1]:+.1f}] (two-level; {c.seeds[0]} vs "
              f"{c.seeds[1]} training seeds, {len(tracks)} test seeds)")
    report["cpu"] = cpu_records(args.state, args.episodes)
    for r in report["cpu"]:
        if r["undercounted"]:
            print(f"{r['cell']}: {r['cpu_seconds']} CPU-s for {r['steps']} updates, under half its method's other "
                  "seeds per update: an attempt before the record was not counted")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
