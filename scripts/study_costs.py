"""Measures the per-update and per-env-step CPU costs the paper-scale study's estimate is built from.

    .venv/bin/python scripts/study_costs.py [--out docs/results/paper_data/costs.json]

Training: each method trains twice on the same synthetic latent dataset (D = 256, the cpu VAE's latent width;
20 episodes x 1000 frames) for `--short` and `--long` updates on one torch thread; CPU-seconds per update =
the difference of the two runs' process CPU time / the difference of their updates (set-up cancels out).
Evaluation: an untrained tiny DT checkpoint drives `--eval-steps` steps of the exact and fast renderers with
its encoder online; CPU-seconds per env step (the same difference method over two episode lengths).
The printed numbers are CPU time, so they hold on a loaded machine better than wall time, but cache and
hyperthread sharing still inflate them when other jobs run: the JSON records the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' synthetic dataset writer

ROWS = {  # name: (model type, overrides)
    "dt": ("dt", {"batch_size": 64}),
    "dt-bf16": ("dt", {"batch_size": 64}),
    "bc": ("bc", {"batch_size": 64}),
    "bc-bf16": ("bc", {"batch_size": 64}),
    "bc-mlp-k1": ("bc-mlp", {"batch_size": 64}),
    "td3bc-k1": ("td3bc", {"batch_size": 256}),
    "cql-k1": ("cql", {"batch_size": 256}),
    "bc-mlp-k20": ("bc-mlp", {"batch_size": 64, "stack": 20}),
    "iql-k1": ("iql", {"batch_size": 256}),
    "iql-k20": ("iql", {"batch_size": 256, "context": 20}),
    "td3bc-k20": ("td3bc", {"batch_size": 256, "context": 20}),
    "cql-k20": ("cql", {"batch_size": 256, "context": 20}),
}


def _cpu_per_update(model: str, overrides: dict, data: Path, short: int, long: int, precision: str) -> float:
    from ldt.training.offline import train

    spent = []
    for steps in (short, long):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.process_time()
            train(model, str(data), Path(tmp) / "run", preset="cpu", progress=False, precision=precision,
                  overrides={**overrides, "steps": steps, "save_every": 10 ** 9, "log_every": 50})
            spent.append(time.process_time() - t0)
    return (spent[1] - spent[0]) / (long - short)


def _cpu_per_env_step(policy: str, renderer: str, short: int, long: int) -> float:
    from ldt.evaluation.loop import EvalConfig, evaluate

    spent = []
    for steps in (short, long):
        t0 = time.process_time()
        evaluate(EvalConfig(policy=policy, episodes=2, max_steps=steps, workers=1, renderer=renderer))
        spent.append(time.process_time() - t0)
    return (spent[1] - spent[0]) / (2 * (long - short))


def main() -> None:
    import torch
    from latent_data import write_latent_dataset

    from ldt.data.contracts import folder_hash
    from ldt.models.vae import VAEGAN, preset_config

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/paper_data/costs.json"))
    parser.add_argument("--short", type=int, default=20)
    parser.add_argument("--long", type=int, default=120)
    parser.add_argument("--eval-steps", type=int, nargs=2, default=(100, 400))
    parser.add_argument("--rows", default=",".join(ROWS), help="training rows to measure ('' for none)")
    parser.add_argument("--no-eval", action="store_true", help="skip the evaluation rows")
    args = parser.parse_args()
    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="study-costs-"))
    torch.manual_seed(0)
    vae = VAEGAN(preset_config("cpu"))
    vae.save_pretrained(work / "vae")
    encoder = {"repo_id": str(work / "vae"), "hash": folder_hash(work / "vae")}
    data = write_latent_dataset(work / "lat", [1000] * 20, dim=vae.latent_dim, encoder=encoder)
    from ldt.core.precision import cpu_kernels

    # the CPU they were measured on: costs move with its instruction sets (emulated bf16 is ~3x fp32 on AVX2)
    out = {"load_average": os.getloadavg(), "threads": 1, "cpu": cpu_kernels(), "train_cpu_s_per_update": {},
           "eval_cpu_s_per_step": {}}
    if args.out.is_file():  # a rerun of some rows keeps the others' numbers
        old = json.loads(args.out.read_text())
        for key in ("train_cpu_s_per_update", "eval_cpu_s_per_step", "data_cpu_s"):
            if key in old:
                out[key] = old[key]
    for name in [r for r in args.rows.split(",") if r]:
        model, overrides = ROWS[name]
        precision = "bf16" if name.endswith("bf16") else "fp32"
        cost = _cpu_per_update(model, overrides, data, args.short, args.long, precision)
        out["train_cpu_s_per_update"][name] = round(cost, 5)
        print(f"{name}: {cost * 1000:.1f} CPU ms per update (batch {overrides['batch_size']})", flush=True)
    from ldt.training.offline import train

    ckpt = train("dt", str(data), work / "dt", preset="cpu", progress=False, overrides={"steps": 2})
    for renderer in () if args.no_eval else ("exact", "fast"):
        cost = _cpu_per_env_step(str(ckpt), renderer, *args.eval_steps)
        out["eval_cpu_s_per_step"][f"dt-{renderer}"] = round(cost, 5)
        print(f"eval dt, {renderer} renderer: {cost * 1000:.2f} CPU ms per env step", flush=True)
    out["load_average_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
