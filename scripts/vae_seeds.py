"""The VAE-GAN's seed band: train one preset with several seeds on one dataset and one holdout split.

    python scripts/vae_seeds.py --dataset RAW --out runs/vae-seeds [--preset cpu] [--seeds 0 1 2]
        [--variant vaegan|ae] [--bar-weight W] [--threads 1] [--frame-stride 1] [--precision auto] [--probe]

Resumable: each seed trains into OUT/seed-S with `ldt train-vae`; a finished seed (metrics.json) is kept, an
interrupted one is resumed from its training_state. Every seed uses the same holdout episodes (--split-seed
0), so the band measures the training, not the draw of episodes. Writes OUT/seeds.md and OUT/seeds.json:
per seed the chosen checkpoint's holdout PSNR / SSIM, its step, the AE phase's and the last step's PSNR;
then mean ± std and whether every seed lies within ±1 dB of the mean and every chosen checkpoint within
1 dB of its own AE phase (issue 15's bars). With --probe each seed's encoder also encodes the dataset
(OUT/probe-S/latent, outside the checkpoint) and `ldt probe` fits the latent probes there (OUT/probe-S/probe): the
table gains the held-out R² of each quantity per seed and their mean ± std.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def train_seed(dataset: str, out: Path, preset: str, seed: int, extra: list[str]) -> dict:
    from ldt.cli.main import main as ldt

    if not (out / "metrics.json").exists():
        resume = ["--resume"] if (out / "training_state" / "state.pt").exists() else []
        argv = ["train-vae", "--dataset", dataset, "--out", str(out), "--preset", preset, "--seed", str(seed),
                "--split-seed", "0", *extra] if not resume else \
            ["train-vae", "--dataset", dataset, "--out", str(out), "--resume", *extra]
        if ldt(argv) != 0:
            raise SystemExit(f"train-vae failed for seed {seed}: {' '.join(argv)}")
    return json.loads((out / "metrics.json").read_text())


def probe_seed(dataset: str, vae: Path, out: Path, precision: str, threads: int) -> dict:
    """Held-out R² per probed quantity of one seed's encoder (encode, then `ldt probe`; both skipped when done)."""
    from ldt.cli.main import main as ldt

    latent, probe = out / "latent", out / "probe"
    if not (probe / "probes.json").exists():
        if not latent.exists():  # encode writes atomically: a folder there is complete
            if ldt(["encode", "--dataset", dataset, "--vae", str(vae), "--out", str(latent),
                    "--threads", str(threads), "--precision", precision]) != 0:
                raise SystemExit(f"encode failed for {vae}")
        if ldt(["probe", "--dataset", str(latent), "--vae", str(vae), "--out", str(probe)]) != 0:
            raise SystemExit(f"probe failed for {latent}")
    return {q: v["r2_holdout"] for q, v in json.loads((probe / "probes.json").read_text())["probes"].items()}


def _std(x) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0


def summarise(rows: list[dict]) -> dict:
    ps = np.array([r["psnr"] for r in rows])
    mean = float(ps.mean())
    out = {"psnr_mean": mean, "psnr_std": _std(ps),
            "psnr_min": float(ps.min()), "psnr_max": float(ps.max()),
            "within_1db_of_mean": bool(np.all(np.abs(ps - mean) <= 1.0)),
            "never_1db_below_ae_phase": all(r["ae_phase_psnr"] is None or r["psnr"] >= r["ae_phase_psnr"] - 1.0
                                            for r in rows),
            "ssim_mean": float(np.mean([r["ssim"] for r in rows]))}
    if "r2" in rows[0]:  # probed (--probe)
        r2 = {q: [r["r2"][q] for r in rows] for q in rows[0]["r2"]}
        out["r2_mean"] = {q: float(np.mean(v)) for q, v in r2.items()}
        out["r2_std"] = {q: _std(v) for q, v in r2.items()}
    return out


def table(rows: list[dict], summary: dict, header: str) -> str:
    quantities = list(rows[0].get("r2", {})) if rows else []
    lines = [header, "",
             "| seed | holdout PSNR (dB) | SSIM | chosen step | AE-phase PSNR | last-step PSNR | train min |"
             + "".join(f" R² {q} |" for q in quantities),
             "|---|---|---|---|---|---|---|" + "---|" * len(quantities)]
    for r in rows:
        ae = f"{r['ae_phase_psnr']:.2f}" if r["ae_phase_psnr"] is not None else "–"
        lines.append(f"| {r['seed']} | {r['psnr']:.2f} | {r['ssim']:.4f} | {r['step']} | {ae} | "
                     f"{r['last_psnr']:.2f} | {r['train_seconds'] / 60:.1f} |"
                     + "".join(f" {r['r2'][q]:.3f} |" for q in quantities))
    s = summary
    if quantities:
        lines += ["", "held-out R², mean ± std over seeds: " + ", ".join(
            f"{q} {s['r2_mean'][q]:.3f} ± {s['r2_std'][q]:.3f}" for q in quantities)]
    lines += ["", f"PSNR {s['psnr_mean']:.2f} ± {s['psnr_std']:.2f} dB "
              f"(range {s['psnr_min']:.2f}–{s['psnr_max']:.2f}); "
              f"every seed within ±1 dB of the mean: {s['within_1db_of_mean']}; every chosen checkpoint within 1 dB "
              f"of its AE phase or above: {s['never_1db_below_ae_phase']}"]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--preset", default="cpu")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--variant", default="vaegan", choices=["vaegan", "ae"])
    p.add_argument("--bar-weight", type=float, default=None, help="train-vae --bar-weight (default: the preset's)")
    p.add_argument("--probe", action="store_true", help="also encode with each seed and fit the latent probes")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--frame-stride", type=int, default=1)
    p.add_argument("--precision", default="auto")
    p.add_argument("--steps", type=int, default=None, help="override the preset's steps (a shorter band)")
    args = p.parse_args()
    extra = ["--threads", str(args.threads), "--frame-stride", str(args.frame_stride), "--precision", args.precision,
             "--variant", args.variant, *(["--steps", str(args.steps)] if args.steps else []),
             *(["--bar-weight", str(args.bar_weight)] if args.bar_weight is not None else [])]
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in args.seeds:
        m = train_seed(args.dataset, args.out / f"seed-{seed}", args.preset, seed, extra)
        rows.append({"seed": seed, "psnr": m["holdout"]["psnr"], "ssim": m["holdout"]["ssim"],
                     "step": m["checkpoint"]["step"], "last_psnr": m["last_step"]["psnr"],
                     "ae_phase_psnr": (m.get("ae_phase") or {}).get("psnr"), "train_seconds": m["train_seconds"],
                     "holdout_episodes": m["holdout_episodes"]})
        if args.probe:
            rows[-1]["r2"] = probe_seed(args.dataset, args.out / f"seed-{seed}", args.out / f"probe-{seed}",
                                        args.precision, args.threads)
    summary = summarise(rows)
    bar = f", indicator-bar weight {args.bar_weight:g}" if args.bar_weight is not None else ""
    header = (f"`{args.preset}` preset, variant `{args.variant}`{bar}, {len(rows)} seeds on `{args.dataset}` "
              f"(holdout episodes {rows[0]['holdout_episodes']}, the same for every seed)")
    text = table(rows, summary, header)
    (args.out / "seeds.md").write_text(text + "\n")
    (args.out / "seeds.json").write_text(json.dumps({"rows": rows, "summary": summary}, indent=2) + "\n")
    print(text)


if __name__ == "__main__":
    main()
