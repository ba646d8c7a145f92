"""Evaluation episodes/s of a DT: sequential (one env per worker, fp32: the path `ldt eval` had) vs batched, one run.

The policy is the `cpu` reproduction's size (VAE-GAN `cpu` preset, DT D=256, K=20, 128-dim, 3 layers) with
untrained weights, unless --policy names a real checkpoint. An untrained DT brakes as hard as it accelerates, so
its action head's bias is set to full gas / no brake (the car drives and the env renders a moving road, as for a
trained one). Modes, all on the same seeds and `--workers` processes:

  before            --envs-per-worker 1 --precision fp32, LDT_UNPADDED_FP32=1: exactly the computation of the
                    evaluation before batching (one episode at a time per worker, batch-of-one encoder)
  sequential-fp32   --envs-per-worker 1 --precision fp32   (a lone frame encoded in a batch of two)
  batched-fp32      --envs-per-worker N --precision fp32
  sequential-auto   --envs-per-worker 1 --precision auto   (bf16 where the CPU has AMX / AVX512-BF16)
  batched-auto      --envs-per-worker N --precision auto   (ldt eval's default)
  batched-auto-fast the same with --renderer fast (CarRacing drawn at the frame's resolution, ldt/env/lowres_renderer.py)

Modes are interleaved round by round, so load from other processes hits them alike; each mode's episodes/s per
round and its ratio to the first mode given (`before`) in the same round (median, min–max over rounds) are
printed. Returns per seed are compared with the sequential mode of the same precision, where it ran (a
deterministic policy must give the same returns batched). Worker start-up is inside every timing.

    python scripts/bench_eval.py [--episodes 32] [--max-steps 200] [--workers 2] [--envs-per-worker 16]
                                 [--rounds 2] [--policy DIR] [--json F]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

# mode -> (envs per worker, None = --envs-per-worker; precision; LDT_UNPADDED_FP32, see LatentPolicy; renderer)
MODES = {"before": (1, "fp32", "1", "exact"), "sequential-fp32": (1, "fp32", "0", "exact"),
         "batched-fp32": (None, "fp32", "0", "exact"), "sequential-auto": (1, "auto", "0", "exact"),
         "batched-auto": (None, "auto", "0", "exact"), "batched-auto-fast": (None, "auto", "0", "fast")}


def make_checkpoint(root: Path) -> Path:
    """An untrained DT of the cpu preset's size on an untrained cpu-preset VAE-GAN, as a loadable checkpoint."""
    import torch

    from ldt.data.contracts import folder_hash
    from ldt.models.dt import PRESETS, DecisionTransformer, DTConfig
    from ldt.models.vae import VAEGAN, preset_config

    torch.manual_seed(0)
    vae = VAEGAN(preset_config("cpu"))
    vae.save_pretrained(root / "vae")
    cfg = DTConfig(**{k: v for k, v in PRESETS["cpu"].items() if k in DTConfig.__dataclass_fields__})
    cfg.state_dim, cfg.target_return = vae.latent_dim, 900.0
    cfg.encoder = {"repo_id": str(root / "vae"), "hash": folder_hash(root / "vae")}
    cfg.transform = vae.transform.to_dict()
    dt = DecisionTransformer(cfg)
    with torch.no_grad():  # steer from the latents, full gas, no brake (tanh-bounded head)
        dt.head.proj.bias.copy_(torch.tensor([0.0, 3.0, -3.0]))
    with contextlib.redirect_stdout(io.StringIO()):
        dt.save_pretrained(root / "dt")
    return root / "dt"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default=None, help="a dt/bc checkpoint (default: an untrained cpu-size DT)")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs-per-worker", type=int, default=16)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seed", type=int, default=1_000_003)
    p.add_argument("--modes", default="before,sequential-fp32,batched-fp32,sequential-auto,batched-auto",
                   help=f"comma-separated subset of {', '.join(MODES)}; the first is the baseline")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()

    import os

    os.environ.setdefault("TQDM_DISABLE", "1")
    from ldt.evaluation.loop import EvalConfig, evaluate
    from ldt.core.precision import resolve_precision

    modes = [m for m in args.modes.split(",") if m]
    tmp = tempfile.TemporaryDirectory(prefix="bench_eval_")
    policy = args.policy or str(make_checkpoint(Path(tmp.name)))
    print(f"policy {policy}; {args.episodes} episodes x {args.max_steps} steps, {args.workers} workers, "
          f"{args.envs_per_worker} envs per batched worker; auto = {resolve_precision('auto', 'cpu')}; "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    rates: dict[str, list[float]] = {m: [] for m in modes}
    returns: dict[str, list[float]] = {}
    for r in range(args.rounds):
        for mode in modes:
            envs, precision, unpadded, renderer = MODES[mode]
            os.environ["LDT_UNPADDED_FP32"] = unpadded  # read by the policy in every worker process
            cfg = EvalConfig(policy=policy, episodes=args.episodes, seed=args.seed, workers=args.workers,
                             envs_per_worker=envs or args.envs_per_worker, precision=precision,
                             max_steps=args.max_steps, renderer=renderer)
            t0 = time.perf_counter()
            res = evaluate(cfg)
            wall = time.perf_counter() - t0
            rates[mode].append(args.episodes / wall)
            returns.setdefault(mode, res["returns"])
            print(f"round {r} {mode:16s} {wall:7.1f} s  {args.episodes / wall:6.3f} episodes/s  "
                  f"{sum(res['lengths']) / wall:7.0f} steps/s", flush=True)
    base = modes[0]
    print(f"\n| mode | episodes/s (median) | × {base} (median, min–max over rounds) | "
          "returns equal to the sequential mode of its precision |")
    print("|---|---|---|---|")
    table = {}
    for mode in modes:
        ratios = [a / b for a, b in zip(rates[mode], rates[base])]
        # the fast renderer draws other pixels: its returns may differ, so none is compared
        ref = "sequential-" + mode.split("-", 1)[1] if "-" in mode and MODES[mode][3] == "exact" else None
        row = {"episodes_per_s": rates[mode], "ratios": ratios}
        check = "–"
        if ref in returns and ref != mode:
            diff = max(abs(a - b) for a, b in zip(returns[mode], returns[ref]))
            row |= {"returns_equal": returns[mode] == returns[ref], "max_return_diff": diff}
            check = "yes" if returns[mode] == returns[ref] else f"no (max diff {diff:.3g})"
        table[mode] = row
        print(f"| {mode} | {statistics.median(rates[mode]):.3f} | {statistics.median(ratios):.2f}× "
              f"({min(ratios):.2f}–{max(ratios):.2f}) | {check} |")
    if args.json:
        args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json)}, "modes": table}, indent=2))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
