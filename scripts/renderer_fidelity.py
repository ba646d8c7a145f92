"""How faithful the `fast` renderer is to gymnasium's CarRacing-v3: frames, latents and returns.

    python scripts/renderer_fidelity.py --seeds 0 1 2                         # frames: PSNR per regime
    python scripts/renderer_fidelity.py --vae RUN/data/vae --latents RUN/data/latent   # + latent distance
    python scripts/renderer_fidelity.py --frames-only=false --policy RUN/runs/dt/seed0 --policy pursuit:skill=0.9 \\
        --episodes 50 --best-return 659.5 --out docs/results/renderer_fidelity.json          # + paired returns

1. Frames: the stock env and the fast env step side by side under closed-loop drivers (the actions are
   computed from the stock env's state; the physics are identical, which tests/test_lowres_renderer.py asserts
   step by step), one driver per regime: on the road, on the grass beside it, off the playfield, each
   drive's first second being the zoom-in. PSNR of every frame at 96x96 RGB and at the model's input
   (64x64 grayscale, `ldt.env.factory.ObsTransform`), per regime.
2. Latents: both frame sets through an encoder (`--vae`); |z_fast - z_stock| per dimension as a fraction of
   that dimension's std over a latent dataset (`--latents`, else over the stock frames' latents).
3. Returns: each `--policy` evaluated with `ldt eval`'s code on the same `--episodes` test seeds with the
   exact and the fast renderer; the paired difference per seed, its mean and 95% CI (t), and the mean as a
   fraction of `--best-return` (the best behaviour policy's return).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from bench_env import DRIVERS  # noqa: E402  (the same regimes as the speed benchmark)

import ldt  # noqa: E402, F401
from ldt.env.factory import ObsTransform, make_env  # noqa: E402

ZOOM_STEPS = 50  # the camera zooms in over the first second (CarRacing's t < 1)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean(np.square(a.astype(np.float64) - b.astype(np.float64))))
    return 99.0 if mse == 0 else float(10 * np.log10(255.0 ** 2 / mse))


def drive_pairs(seeds: list[int], steps: int) -> dict[str, tuple[list, list]]:
    """Regime -> (stock frames, fast frames), from every driver on every seed."""
    frames: dict[str, tuple[list, list]] = {}
    for name, driver in DRIVERS.items():
        for seed in seeds:
            stock, fast = make_env(renderer="stock", max_episode_steps=steps), make_env(renderer="fast",
                                                                                      max_episode_steps=steps)
            obs_s, _ = stock.reset(seed=seed)
            obs_f, _ = fast.reset(seed=seed)
            for t in range(steps + 1):
                regime = "zoom-in" if t < ZOOM_STEPS else name
                pair = frames.setdefault(regime, ([], []))
                pair[0].append(obs_s)
                pair[1].append(obs_f)
                if t == steps:
                    break
                a = driver(stock)
                rs, rf = stock.step(a), fast.step(a)
                if rs[1:4] != rf[1:4]:
                    raise AssertionError(f"{name}, seed {seed}, step {t}: rewards or ends differ: {rs[1:4]} {rf[1:4]}")
                obs_s, obs_f = rs[0], rf[0]
                if rs[2] or rs[3]:
                    break
            stock.close()
            fast.close()
    return frames


def frame_table(frames: dict[str, tuple[list, list]]) -> dict[str, dict]:
    to_model = ObsTransform()
    table = {}
    for regime, (stock, fast) in frames.items():
        rgb = [psnr(a, b) for a, b in zip(stock, fast)]
        model = [psnr(to_model(a), to_model(b)) for a, b in zip(stock, fast)]
        table[regime] = {"frames": len(rgb), "psnr_rgb_mean": float(np.mean(rgb)), "psnr_rgb_min": float(np.min(rgb)),
                         "psnr_model_mean": float(np.mean(model)), "psnr_model_min": float(np.min(model)),
                         "psnr_model_p5": float(np.percentile(model, 5))}
    return table


def latent_table(frames: dict[str, tuple[list, list]], vae: str, latents: str | None) -> dict[str, dict]:
    from ldt.models.encoders import load_encoder

    enc, _, _ = load_encoder(vae, device="cpu")  # (encoder, resolved id, content hash)
    coded = {r: (enc.encode_frames(np.stack(s)), enc.encode_frames(np.stack(f))) for r, (s, f) in frames.items()}
    if latents:
        from ldt.data.contracts import read_columns

        std = read_columns(latents, ["observation.latent"])["observation.latent"].std(axis=0)
        std_from = f"the latent dataset {latents}"
    else:
        std = np.concatenate([s for s, _ in coded.values()]).std(axis=0)
        std_from = "the stock frames' latents"
    std = np.maximum(std, 1e-8)
    table = {}
    for regime, (zs, zf) in coded.items():
        rel = np.abs(zf - zs) / std  # [N, D]
        table[regime] = {"frames": len(zs), "mean_fraction_of_std": float(rel.mean()),
                         "max_dim_mean_fraction": float(rel.mean(axis=0).max()),
                         "relative_l2": float(np.linalg.norm(zf - zs) / max(np.linalg.norm(zs), 1e-12))}
    table["_std_from"] = std_from
    return table


def paired_returns(policies: list[str], episodes: int, seed: int, best: float | None, workers: int,
                   target_return: float | None) -> dict[str, dict]:
    from scipy import stats

    from ldt.evaluation.loop import EvalConfig, evaluate

    rows = {}
    for spec in policies:
        res = {}
        for renderer in ("exact", "fast"):
            res[renderer] = evaluate(EvalConfig(policy=spec, episodes=episodes, seed=seed, workers=workers,
                                                renderer=renderer, target_return=target_return))
        assert res["exact"]["seeds"] == res["fast"]["seeds"]
        d = np.asarray(res["fast"]["returns"]) - np.asarray(res["exact"]["returns"])
        half = float(stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
        row = {"episodes": len(d), "exact_mean": res["exact"]["mean"], "fast_mean": res["fast"]["mean"],
               "diff_mean": float(d.mean()), "diff_ci95": [float(d.mean() - half), float(d.mean() + half)],
               "exact_seconds": res["exact"]["seconds"], "fast_seconds": res["fast"]["seconds"],
               # per seed, so runs on other seeds can be pooled
               "seeds": res["exact"]["seeds"], "exact_returns": res["exact"]["returns"],
               "fast_returns": res["fast"]["returns"]}
        if best:
            row["diff_fraction_of_best"] = float(d.mean() / best)
            row["ci_fraction_of_best"] = [float((d.mean() - half) / best), float((d.mean() + half) / best)]
        rows[spec] = row
        print(f"  {spec}: exact {row['exact_mean']:.1f}, fast {row['fast_mean']:.1f}, paired diff "
              f"{row['diff_mean']:+.1f} [{row['diff_ci95'][0]:+.1f}, {row['diff_ci95'][1]:+.1f}]"
              + (f" = {100 * row['diff_fraction_of_best']:+.2f}% of the best behaviour's {best:.1f}" if best else "")
              + f"; eval wall {row['exact_seconds']:.0f} s exact, {row['fast_seconds']:.0f} s fast", flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="env seeds of the frame drives")
    p.add_argument("--steps", type=int, default=300, help="steps per drive")
    p.add_argument("--vae", default=None, help="encoder checkpoint: also the latent distance")
    p.add_argument("--latents", default=None, help="latent dataset whose per-dimension std scales the distance")
    p.add_argument("--policy", action="append", default=[], help="policy spec or checkpoint (repeatable)")
    p.add_argument("--episodes", type=int, default=50, help="test episodes per policy and renderer")
    p.add_argument("--test-seed", type=int, default=777_000_001, help="draws the test seeds (ldt eval --seed)")
    p.add_argument("--target-return", type=float, default=None, help="for return-conditioned policies")
    p.add_argument("--best-return", type=float, default=None, help="the best behaviour policy's mean return")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--skip-frames", action="store_true", help="only the paired returns")
    p.add_argument("--out", type=Path, default=None, help="JSON of every number printed")
    args = p.parse_args()

    result: dict = {"conditions": vars(args).copy()}
    result["conditions"]["out"] = str(args.out) if args.out else None
    if not args.skip_frames:
        frames = drive_pairs(args.seeds, args.steps)
        result["frames"] = frame_table(frames)
        print(f"frames, stock vs fast (seeds {args.seeds}, <= {args.steps} steps per driver):")
        for regime, r in result["frames"].items():
            print(f"  {regime:>13}: {r['frames']:5d} frames; PSNR 96x96 RGB {r['psnr_rgb_mean']:.1f} dB (min "
                  f"{r['psnr_rgb_min']:.1f}); model input 64x64 gray {r['psnr_model_mean']:.1f} dB (min "
                  f"{r['psnr_model_min']:.1f}, 5th percentile {r['psnr_model_p5']:.1f})", flush=True)
        if args.vae:
            result["latents"] = latent_table(frames, args.vae, args.latents)
            print(f"latents through {args.vae} (fractions of each dimension's std over {result['latents']['_std_from']}):")
            for regime, r in result["latents"].items():
                if not regime.startswith("_"):
                    print(f"  {regime:>13}: mean {100 * r['mean_fraction_of_std']:.2f}% (worst dimension "
                          f"{100 * r['max_dim_mean_fraction']:.2f}%), relative L2 {100 * r['relative_l2']:.2f}%")
    if args.policy:
        print(f"paired returns, exact vs fast, {args.episodes} test seeds from {args.test_seed}:")
        result["returns"] = paired_returns(args.policy, args.episodes, args.test_seed, args.best_return,
                                           args.workers, args.target_return)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
