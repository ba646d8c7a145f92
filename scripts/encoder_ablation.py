"""Encoder ablation: the VAE-GAN against the same network trained without its discriminator (`--variant ae`).

    python scripts/encoder_ablation.py --dataset RAW --out runs/ablation [--preset cpu] [--seed 0]
        [--variants vaegan ae] [--threads 1] [--frame-stride 1]
        [--downstream --dt-preset cpu --dt-seeds 0 1 2 --eval-episodes 20 --workers 2]

Per variant, under OUT/VARIANT/: `vae/` (ldt train-vae), `latent/` (ldt encode), `probe/` (ldt probe, its
table also written into the VAE's card, and the speed-traversal figure), `encode.json` (encode frames/s);
with --downstream also `dt-S/` (ldt train dt, one per DT seed) and `dt-S/eval.json` (ldt eval over seeds
disjoint from the dataset's, as `ldt reproduce` does). Every stage is skipped when its output is complete
and resumed when it was interrupted, so the script can be killed and rerun. Writes OUT/ablation.md and
OUT/ablation.json: holdout PSNR / SSIM, probe R²s, encode frames/s, the prior-sample figure of each
variant, and (with --downstream) the DT return, mean ± std over the DT seeds' mean returns.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

EVAL_SEED = 777_000_001  # ldt.reproduce's: evaluation seeds are drawn from here


def _ldt(argv: list[str]) -> None:
    from ldt.cli import main as ldt

    if ldt(argv) != 0:
        raise SystemExit(f"failed: ldt {' '.join(argv)}")


def train_vae(dataset: str, out: Path, preset: str, seed: int, variant: str, extra: list[str]) -> dict:
    if not (out / "metrics.json").exists():
        if (out / "training_state" / "state.pt").exists():
            _ldt(["train-vae", "--dataset", dataset, "--out", str(out), "--resume", *extra])
        else:
            _ldt(["train-vae", "--dataset", dataset, "--out", str(out), "--preset", preset, "--seed", str(seed),
                  "--split-seed", "0", "--variant", variant, *extra])
    return json.loads((out / "metrics.json").read_text())


def encode(dataset: str, vae: Path, out: Path, info_path: Path, precision: str) -> dict:
    from ldt.encode import encode_dataset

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


def downstream(latent: Path, root: Path, dt_preset: str, seeds: list[int], episodes: int, workers: int,
               dataset_seeds: set[int]) -> list[dict]:
    from ldt.evaluate import EvalConfig, evaluate

    rows = []
    for s in seeds:
        ckpt = root / f"dt-{s}"
        res_path = ckpt / "eval.json"
        if not res_path.exists():
            _ldt(["train", "dt", "--dataset", str(latent), "--out", str(ckpt), "--preset", dt_preset,
                  "--seed", str(s), *(["--resume"] if ckpt.exists() else [])])
            res = evaluate(EvalConfig(policy=str(ckpt), episodes=episodes, seed=EVAL_SEED, workers=workers,
                                      exclude_seeds=dataset_seeds))
            res_path.write_text(json.dumps(res, indent=2) + "\n")
        res = json.loads(res_path.read_text())
        rows.append({"seed": s, "mean": res["mean"], "std": res["std"], "episodes": len(res["returns"])})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variants", nargs="+", default=["vaegan", "ae"], choices=["vaegan", "ae"])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--frame-stride", type=int, default=1)
    p.add_argument("--precision", default="auto", help="train-vae's and encode's compute precision")
    p.add_argument("--steps", type=int, default=None, help="override the VAE preset's steps")
    p.add_argument("--downstream", action="store_true", help="also train and evaluate a DT on each latent set")
    p.add_argument("--dt-preset", default="cpu")
    p.add_argument("--dt-seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    from ldt.cards import episode_summary
    from ldt.hub import resolve_dataset

    extra = ["--threads", str(args.threads), "--frame-stride", str(args.frame_stride), "--precision", args.precision,
             *(["--steps", str(args.steps)] if args.steps else [])]
    dataset_seeds = {int(e["seed"]) for e in episode_summary(resolve_dataset(args.dataset).root)}
    results = {}
    for v in args.variants:
        root = args.out / v
        root.mkdir(parents=True, exist_ok=True)
        m = train_vae(args.dataset, root / "vae", args.preset, args.seed, v, extra)
        enc = encode(args.dataset, root / "vae", root / "latent", root / "encode.json", args.precision)
        pr = probe(root / "latent", root / "vae", root / "probe")
        results[v] = {"psnr": m["holdout"]["psnr"], "ssim": m["holdout"]["ssim"], "step": m["checkpoint"]["step"],
                      "ae_phase_psnr": (m.get("ae_phase") or {}).get("psnr"), "last_psnr": m["last_step"]["psnr"],
                      "r2": {q: pr["probes"][q]["r2_holdout"] for q in pr["probes"]},
                      "encode_fps": enc["frames"] / enc["encode_seconds"],
                      "prior_figure": str(root / "vae" / "fig5_prior_samples.png"),
                      "traversal_figure": str(root / "probe" / "fig_speed_traversal.png")}
        if args.downstream:
            dt = downstream(root / "latent", root, args.dt_preset, args.dt_seeds, args.eval_episodes, args.workers,
                            dataset_seeds)
            means = np.array([r["mean"] for r in dt])
            results[v]["dt"] = {"runs": dt, "mean": float(means.mean()),
                                "std": float(means.std(ddof=1)) if len(means) > 1 else 0.0}

    quantities = list(next(iter(results.values()))["r2"])
    head = ["variant", "holdout PSNR", "SSIM", "chosen step", *[f"R² {q}" for q in quantities], "encode frames/s"]
    if args.downstream:
        head.append(f"DT return ({len(args.dt_seeds)} seeds × {args.eval_episodes} episodes)")
    lines = [f"Encoder ablation on `{args.dataset}` (VAE preset `{args.preset}`, seed {args.seed}, same holdout "
             "episodes for every variant)", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v, r in results.items():
        cells = [v, f"{r['psnr']:.2f}", f"{r['ssim']:.4f}", str(r["step"]), *[f"{r['r2'][q]:.3f}" for q in quantities],
                 f"{r['encode_fps']:.0f}"]
        if args.downstream:
            cells.append(f"{r['dt']['mean']:.1f} ± {r['dt']['std']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *[f"- {v}: prior samples `{r['prior_figure']}`, speed traversal `{r['traversal_figure']}`"
                    for v, r in results.items()]]
    text = "\n".join(lines)
    (args.out / "ablation.md").write_text(text + "\n")
    (args.out / "ablation.json").write_text(json.dumps(results, indent=2) + "\n")
    print(text)


if __name__ == "__main__":
    main()
