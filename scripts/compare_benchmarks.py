"""One method's test returns in two benchmarks, paired: per training seed and per test episode.

    python scripts/compare_benchmarks.py BENCH_A BENCH_B [--method dt] [--latents LATENT_A LATENT_B]

Both benchmarks must have evaluated METHOD for the same training seeds on the same test seeds (checked). Prints
B − A: the mean difference with its standard error over training seeds (the unit that a change of data or
encoder varies: each seed's 20 episodes share one trained model), and over the paired episodes (which
ignores that sharing, so it is the smaller of the two), with each seed's mean and chosen target. With
--latents, also how far the two latent sets' `observation.latent` columns are apart, frame by frame: mean and
max |B − A| in units of A's per-dimension std, and the relative L2 distance.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def seed_evals(bench: Path, method: str) -> dict[int, dict]:
    files = sorted((bench / "eval" / method).glob("seed*.json"))
    if not files:
        raise SystemExit(f"{bench}: no eval/{method}/seed*.json")
    return {int(f.stem[4:]): json.loads(f.read_text()) for f in files}


def compare(a: dict[int, dict], b: dict[int, dict]) -> dict:
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise SystemExit("no training seed evaluated in both")
    per_seed, diffs = [], []
    for s in seeds:
        if a[s]["seeds"] != b[s]["seeds"]:
            raise SystemExit(f"training seed {s}: the two evaluations used different test seeds")
        ra, rb = np.asarray(a[s]["returns"], float), np.asarray(b[s]["returns"], float)
        per_seed.append({"seed": s, "a": float(ra.mean()), "b": float(rb.mean()), "diff": float((rb - ra).mean()),
                         "target_a": a[s].get("target_return"), "target_b": b[s].get("target_return")})
        diffs.append(rb - ra)
    d_seed = np.array([p["diff"] for p in per_seed])
    d_ep = np.concatenate(diffs)
    se = lambda x: float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")  # noqa: E731
    return {"seeds": per_seed, "diff": float(d_ep.mean()), "se_over_seeds": se(d_seed),
            "se_over_episodes": se(d_ep), "episodes": int(len(d_ep))}


def latent_distance(a_root: Path, b_root: Path) -> dict:
    from ldt.data.windows import LatentEpisodes

    za, zb = LatentEpisodes.load(str(a_root)).states, LatentEpisodes.load(str(b_root)).states  # rows in index order
    if za.shape != zb.shape:
        raise SystemExit(f"latent sets differ in shape: {za.shape} vs {zb.shape}")
    rel = np.abs(zb - za) / za.std(0)
    return {"mean_abs_in_std": float(rel.mean()), "max_abs_in_std": float(rel.max()),
            "relative_l2": float(np.linalg.norm(zb - za) / np.linalg.norm(za - za.mean(0)))}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--method", default="dt")
    p.add_argument("--latents", nargs=2, type=Path, metavar=("LATENT_A", "LATENT_B"))
    args = p.parse_args(argv)
    out = compare(seed_evals(args.a, args.method), seed_evals(args.b, args.method))
    for s in out["seeds"]:
        print(f"seed {s['seed']}: A {s['a']:.1f} (target {s['target_a']}), B {s['b']:.1f} (target {s['target_b']}), "
              f"B − A {s['diff']:+.1f}")
    print(f"{args.method}: B − A {out['diff']:+.1f} ± {out['se_over_seeds']:.1f} (SE over {len(out['seeds'])} training "
          f"seeds), ± {out['se_over_episodes']:.1f} (SE over {out['episodes']} paired episodes)")
    if args.latents:
        out["latents"] = latent_distance(*args.latents)
        ld = out["latents"]
        print(f"latents: mean |B − A| {100 * ld['mean_abs_in_std']:.2f}% of A's per-dimension std "
              f"(max {100 * ld['max_abs_in_std']:.1f}%), relative L2 {100 * ld['relative_l2']:.2f}%")
    return out


if __name__ == "__main__":
    main()
