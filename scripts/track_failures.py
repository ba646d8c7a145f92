"""Which test tracks does a row fail on, and do other rows fail on the same ones? Reads a study's eval JSONs.

    python scripts/track_failures.py --out runs/paper-data --rows dt,dt-qdt --compare bc,bc-10%

A failure is a test episode below half the best behaviour policy's median return (as in the study's results.md).
The hard tracks are the test seeds where at least half the episodes of `--rows` (all their training seeds) fail;
every row of `--rows` and `--compare`, and the best behaviour policy, is then scored on the hard tracks and on the
rest: its failure share and mean return on each. Rows that fail on the same tracks share a cause that is in the
tracks; a row that does not, on the same latents, rules the representation out as that cause.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ldt.benchmark.study_report import best_behaviour, by_test_seed, failure_cut, row_tests


def _read(out: Path, paths: list[Path]) -> dict:
    """A row as results.md reads it: each file one training seed's test seeds and returns, with the second draw
    of test seeds (OUT/eval-more) once every seed has it."""
    runs = row_tests(out, paths)
    return {"seeds_list": [r["seeds"] for r in runs], "returns": [r["returns"] for r in runs]}


def row_returns(out: Path, name: str, size: int) -> dict[int, list[float]]:
    paths = sorted((out / "eval" / f"e{size}" / name).glob("seed*.json"))
    if not paths:
        raise SystemExit(f"{out}: no eval/e{size}/{name}/seed*.json (has the row been tested?)")
    row = _read(out, paths)
    return by_test_seed(row["seeds_list"], row["returns"])


def best_of_behaviour(out: Path) -> tuple[str, float, dict[int, list[float]]]:
    """The best behaviour policy (ldt.benchmark.study_report's choice), its failure cut and its returns."""
    rows = [{"name": p.stem, **_read(out, [p])} for p in sorted((out / "eval" / "behaviour").glob("*.json"))]
    if not rows:
        raise SystemExit(f"{out}: no eval/behaviour/*.json")
    best = best_behaviour(rows)
    return best["name"], failure_cut(best), by_test_seed(best["seeds_list"], best["returns"])


def split(rows: dict[str, dict[int, list[float]]], hard_rows: list[str], cut: float) -> set[int]:
    seeds = set.intersection(*(set(rows[n]) for n in hard_rows))
    return {s for s in seeds if np.mean([r < cut for n in hard_rows for r in rows[n][s]]) >= 0.5}


def table(rows: dict[str, dict[int, list[float]]], hard: set[int], cut: float) -> list[str]:
    lines = ["| row | failures on the hard tracks | on the rest | mean return on the hard tracks | on the rest |",
             "|---|---|---|---|---|"]
    for name, by_seed in rows.items():
        on = [r for s in by_seed if s in hard for r in by_seed[s]]
        off = [r for s in by_seed if s not in hard for r in by_seed[s]]
        fail = [f"{np.mean(np.array(x) < cut):.0%}" if x else "–" for x in (on, off)]
        mean = [f"{np.mean(x):.0f}" if x else "–" for x in (on, off)]
        lines.append(f"| {name} | {fail[0]} | {fail[1]} | {mean[0]} | {mean[1]} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="a study folder (ldt benchmark --preset paper-data)")
    parser.add_argument("--rows", required=True, help="the rows whose failures define the hard tracks (comma list)")
    parser.add_argument("--compare", default="", help="more rows scored on the same split (comma list)")
    parser.add_argument("--size", type=int, default=303, help="the data size the rows were trained at")
    args = parser.parse_args(argv)
    hard_rows = [n for n in args.rows.split(",") if n]
    names = hard_rows + [n for n in args.compare.split(",") if n and n not in hard_rows]
    best, cut, best_returns = best_of_behaviour(args.out)
    rows = {n: row_returns(args.out, n, args.size) for n in names}
    hard = split(rows, hard_rows, cut)
    rows[f"{best} (behaviour)"] = best_returns
    print(f"failure: a return below {cut:.0f} (half the median of {best}); hard tracks: {len(hard)} of "
          f"{len(set(best_returns))} test seeds, where half or more of the episodes of {', '.join(hard_rows)} fail\n")
    print("\n".join(table(rows, hard, cut)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
