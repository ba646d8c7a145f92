"""Encoder ablation: the VAE-GAN against the same network trained without its discriminator (`--variant ae`)
and against the VAE-GAN whose reconstruction loss weights the indicator bar's rows (`vaegan-bar`).

    python scripts/encoder_ablation.py --dataset RAW --out runs/ablation [--preset cpu] [--seed 0]
        [--variants vaegan ae vaegan-bar] [--bar-weight 10] [--threads 1] [--frame-stride 1]
        [--downstream [--bench-preset cpu] [--dt-seeds 3] [--workers 2] [--reuse-benchmark vaegan=BENCH_DIR]]

Per variant, under OUT/VARIANT/: `vae/` (ldt train-vae), `latent/` (ldt encode), `probe/` (ldt probe, its
table also written into the VAE's card, and the speed-traversal figure), `encode.json` (encode frames/s);
with --downstream also `bench/`: `ldt benchmark --methods dt` on that latent set, i.e. the results table's
plain-DT row with its protocol (steps, training seeds, target chosen on validation seeds, the same test
seeds, the behaviour policies beside it). `--reuse-benchmark VARIANT=DIR` takes that row from a finished
benchmark instead, after checking that its latents were encoded by this variant's encoder. Every stage is
skipped when its output is complete and resumed when it was interrupted, so the script can be killed and
rerun. Writes OUT/ablation.md and OUT/ablation.json: holdout PSNR / SSIM, probe R²s, encode frames/s, the
prior-sample figure of each variant, and (with --downstream) the DT row: mean ± std over every test episode,
the std of the seed means, IQM with its 95% CI, and the ratio to the best behaviour policy.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _ldt(argv: list[str]) -> None:
    from ldt.cli.main import main as ldt

    if ldt(argv) != 0:
        raise SystemExit(f"failed: ldt {' '.join(argv)}")


# each variant's train-vae flags; {bar} is --bar-weight
VARIANTS = {"vaegan": ["--variant", "vaegan"], "ae": ["--variant", "ae"],
            "vaegan-bar": ["--variant", "vaegan", "--bar-weight", "{bar}"]}


def train_vae(dataset: str, out: Path, preset: str, seed: int, variant: list[str], extra: list[str]) -> dict:
    if not (out / "metrics.json").exists():
        if (out / "training_state" / "state.pt").exists():
            _ldt(["train-vae", "--dataset", dataset, "--out", str(out), "--resume", *extra])
        else:
            _ldt(["train-vae", "--dataset", dataset, "--out", str(out), "--preset", preset, "--seed", str(seed),
                  "--split-seed", "0", *variant, *extra])
    return json.loads((out / "metrics.json").read_text())


def encode(dataset: str, vae: Path, out: Path, info_path: Path, precision: str) -> dict:
    from ldt.encode.dataset import encode_dataset

    if not info_path.exists():
        if out.exists():  # encode writes atomically: a folder at --out is complete, but its timing was lost
            raise SystemExit(f"{out} exists without {info_path}; remove {out} to re-encode and time it")
        info = encode_dataset(dataset, str(vae), out, precision=precision)
        info_path.write_text(json.dumps(info, indent=2) + "\n")
    return json.loads(info_path.read_text())


def probe(latent: Path, vae: Path, out: Path) -> dict:
    if not (out / "probes.json").exists():
        _ldt(["probe", "--dataset", str(latent), "--vae", str(vae), "--out", str(out), "--write-card"])
    return json.loads((out / "probes.json").read_text())


def downstream(latent: Path, bench: Path, preset: str, seeds: int, workers: int, reuse: Path | None) -> dict:
    """The plain DT row of `ldt benchmark --methods dt` on this latent set: the results table's protocol (its
    steps, training seeds, target chosen on validation seeds, test seeds), so the return compares with its `dt` row.

    `reuse` names a finished benchmark whose latent set was encoded by this variant's encoder (checked by the
    encoder hash both datasets record), so the variant the results table already used is not trained again.
    """
    from ldt.benchmark.presets import METHODS
    from ldt.benchmark.data import dataset_facts as _dataset_facts
    from ldt.benchmark.report import collect_rows
    from ldt.data.contracts import read_ldt_meta
    from ldt.core.checked_reads import read_json

    if reuse is not None:
        settings = read_json(reuse / "benchmark.json")["settings"]
        used = Path(settings["dataset"]) if settings["dataset"] else reuse / "data" / "latent"
        mine, theirs = read_ldt_meta(latent)["encoder"]["hash"], read_ldt_meta(used)["encoder"]["hash"]
        if mine != theirs:
            raise SystemExit(f"--reuse-benchmark {reuse}: its latents ({used}) come from encoder {theirs[:12]}, "
                             f"not this variant's {mine[:12]} ({latent})")
        if settings["seeds"] != seeds:
            raise SystemExit(f"--reuse-benchmark {reuse}: {settings['seeds']} training seeds, not --dt-seeds {seeds}")
        bench, latent = reuse, used
    else:
        _ldt(["benchmark", "--preset", preset, "--dataset", str(latent), "--methods", "dt", "--seeds", str(seeds),
              "--out", str(bench), "--workers", str(workers)])
    rows = collect_rows(bench, [METHODS["dt"]], _dataset_facts(latent), seeds)
    dt = next((r for r in rows if r["name"] == "dt"), None)
    if dt is None:
        raise SystemExit(f"{bench}: the dt row is not evaluated for every seed; rerun to resume it")
    best = max((r for r in rows if r["kind"] != "offline"), key=lambda r: r["summary"].mean)
    return {"benchmark": str(bench), **dt["summary"].to_dict(), "target": dt["target"],
            "best_behaviour": {"name": best["name"], "mean": best["summary"].mean}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variants", nargs="+", default=["vaegan", "ae"], choices=list(VARIANTS))
    p.add_argument("--bar-weight", type=float, default=10.0, help="vaegan-bar's weight of the indicator rows")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--frame-stride", type=int, default=1)
    p.add_argument("--precision", default="auto", help="train-vae's and encode's compute precision")
    p.add_argument("--steps", type=int, default=None, help="override the VAE preset's steps")
    p.add_argument("--downstream", action="store_true",
                   help="also run `ldt benchmark --methods dt` on each latent set (OUT/VARIANT/bench)")
    p.add_argument("--bench-preset", default="cpu", help="the benchmark preset of the downstream DT row")
    p.add_argument("--dt-seeds", type=int, default=3, help="training seeds of the downstream DT row")
    p.add_argument("--reuse-benchmark", action="append", default=[], metavar="VARIANT=DIR",
                   help="take VARIANT's DT row from this finished benchmark (its latents must share the encoder)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    reuse = dict(kv.split("=", 1) for kv in args.reuse_benchmark)
    if set(reuse) - set(args.variants):
        p.error(f"--reuse-benchmark: {sorted(set(reuse) - set(args.variants))} not among --variants")
    extra = ["--threads", str(args.threads), "--frame-stride", str(args.frame_stride), "--precision", args.precision,
             *(["--steps", str(args.steps)] if args.steps else [])]
    results = {}
    for v in args.variants:
        root = args.out / v
        root.mkdir(parents=True, exist_ok=True)
        flags = [f.format(bar=args.bar_weight) for f in VARIANTS[v]]
        m = train_vae(args.dataset, root / "vae", args.preset, args.seed, flags, extra)
        enc = encode(args.dataset, root / "vae", root / "latent", root / "encode.json", args.precision)
        pr = probe(root / "latent", root / "vae", root / "probe")
        results[v] = {"psnr": m["holdout"]["psnr"], "ssim": m["holdout"]["ssim"], "step": m["checkpoint"]["step"],
                      "ae_phase_psnr": (m.get("ae_phase") or {}).get("psnr"), "last_psnr": m["last_step"]["psnr"],
                      "r2": {q: pr["probes"][q]["r2_holdout"] for q in pr["probes"]},
                      "encode_fps": enc["frames"] / enc["encode_seconds"],
                      "prior_figure": str(root / "vae" / "fig5_prior_samples.png"),
                      "traversal_figure": str(root / "probe" / "fig_speed_traversal.png")}
        if args.downstream:
            results[v]["dt"] = downstream(root / "latent", root / "bench", args.bench_preset, args.dt_seeds,
                                          args.workers, Path(reuse[v]) if v in reuse else None)

    quantities = list(next(iter(results.values()))["r2"])
    head = ["variant", "holdout PSNR", "SSIM", "chosen step", *[f"R² {q}" for q in quantities], "encode frames/s"]
    if args.downstream:
        head += [f"DT return ({args.dt_seeds} seeds, mean ± std)", "std of seed means", "IQM [95% CI]",
                 "DT / best behaviour"]
    lines = [f"Encoder ablation on `{args.dataset}` (VAE preset `{args.preset}`, seed {args.seed}, same holdout "
             "episodes for every variant)", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v, r in results.items():
        cells = [v, f"{r['psnr']:.2f}", f"{r['ssim']:.4f}", str(r["step"]), *[f"{r['r2'][q]:.3f}" for q in quantities],
                 f"{r['encode_fps']:.0f}"]
        if args.downstream:
            d = r["dt"]
            cells += [f"{d['mean']:.1f} ± {d['std']:.1f}", f"{d['seed_std']:.1f}" if d["seed_std"] is not None else "–",
                      f"{d['iqm']:.1f} [{d['iqm_ci'][0]:.1f}, {d['iqm_ci'][1]:.1f}]",
                      f"{d['mean'] / d['best_behaviour']['mean']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *[f"- {v}: prior samples `{r['prior_figure']}`, speed traversal `{r['traversal_figure']}`"
                    for v, r in results.items()]]
    text = "\n".join(lines)
    (args.out / "ablation.md").write_text(text + "\n")
    (args.out / "ablation.json").write_text(json.dumps(results, indent=2) + "\n")
    print(text)


if __name__ == "__main__":
    main()
