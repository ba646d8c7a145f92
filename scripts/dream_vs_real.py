"""Does the dream rank checkpoints as the real env does? Every snapshot of a study's curve rows scored in a world
model's dream, beside its real validation mean and its test-set mean (the study's `curve_tests`).

    python scripts/dream_vs_real.py runs/paper-claim --world-model runs/wm --episodes 50 [--out dream_vs_real.json]

Prints, over every (row, training seed, snapshot): the Spearman of dream against test means (the dreams' plain
returns, and their expected ones, weighted by the model's termination probability); per run, the test
return lost (regret) against the test oracle by choosing the snapshot in the dream, on real validation (the study's
own choice, all its episodes) and on its first 4 validation episodes (paper-data's protocol); and CPU-seconds per
dream episode against a real validation episode (the select cells' CPU / episodes) and a real test episode (the
curve cells'), with what one run's choice costs each way.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def summarise(runs: list[dict]) -> dict:
    """`runs`: [{"name", "steps", "dream": [..], "val": [..], "test": [..]}] (one mean per snapshot each)."""
    from scipy.stats import spearmanr

    dream = np.concatenate([r["dream"] for r in runs])
    test = np.concatenate([r["test"] for r in runs])
    regret = {"dream": [], "dream-expected": [], "validation": [], "validation-4": []}
    for r in runs:
        best = max(r["test"])
        regret["dream"].append(best - r["test"][int(np.argmax(r["dream"]))])
        if "dream_expected" in r:
            regret["dream-expected"].append(best - r["test"][int(np.argmax(r["dream_expected"]))])
        regret["validation"].append(best - r["test"][int(np.argmax(r["val"]))])
        if "val4" in r:  # (a run whose validation kept no per-episode returns has none)
            regret["validation-4"].append(best - r["test"][int(np.argmax(r["val4"]))])
    expected = [r["dream_expected"] for r in runs if "dream_expected" in r]
    extra = ({"spearman_dream_expected_test": float(spearmanr(np.concatenate(expected), test)[0])}
             if len(expected) == len(runs) else {})
    return {"snapshots": int(len(dream)), "spearman_dream_test": float(spearmanr(dream, test)[0]), **extra,
            "spearman_validation_test": float(spearmanr(np.concatenate([r["val"] for r in runs]), test)[0]),
            "regret": {k: float(np.mean(v)) for k, v in regret.items() if v}, "runs": len(runs)}


def _runs(out: Path, study, world_model: str, episodes: int) -> tuple[list[dict], float]:
    from ldt.benchmark.study import curve_path, run_dir
    from ldt.evaluation.dream import dream_evaluate
    from ldt.training.snapshots import snapshot_path, snapshot_steps

    runs, cpu = [], 0.0
    for m in (m for m in study.methods if m.curve_tests):
        steps = snapshot_steps(m.steps, study.snapshots)
        for seed in range(m.seeds):
            run = run_dir(out, m, study.episodes, seed)
            tests = [curve_path(out, m, study.episodes, seed, s) for s in steps]
            if not (run / "validation.json").is_file() or not all(p.is_file() for p in tests):
                continue
            val = json.loads((run / "validation.json").read_text())["scores"]
            t0 = time.process_time()
            dreams = [dream_evaluate(str(snapshot_path(run, s)), world_model, episodes=episodes) for s in steps]
            cpu += time.process_time() - t0
            runs.append({"name": f"{m.name}/seed{seed}", "steps": steps, "dream": [d["mean"] for d in dreams],
                         "dream_expected": [d["expected_mean"] for d in dreams],
                         "val": [val[str(s)]["mean"] for s in steps],
                         "test": [float(np.mean(json.loads(p.read_text())["returns"])) for p in tests]})
            if all(len(val[str(s)].get("returns", [])) >= 4 for s in steps):
                runs[-1]["val4"] = [float(np.mean(val[str(s)]["returns"][:4])) for s in steps]
    return runs, cpu


def main(argv: list[str] | None = None) -> int:
    from ldt.benchmark.cells import Ledger
    from ldt.benchmark.study import find_study

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="the study's --out folder")
    parser.add_argument("--preset", default="paper-claim", help="the study's preset.toml, or its name")
    parser.add_argument("--world-model", required=True, help="a world model trained on the study's latent data")
    parser.add_argument("--episodes", type=int, default=50, help="dream episodes per snapshot")
    parser.add_argument("--out-json", type=Path, default=None, help="write the rows and the summary here")
    args = parser.parse_args(argv)
    study = find_study(args.preset)
    runs, cpu = _runs(args.out, study, args.world_model, args.episodes)
    if not runs:
        print(f"{args.out}: no curve row has both validation.json and every snapshot's test on record yet")
        return 1
    res = summarise(runs)
    records = Ledger(args.out).records()
    res["cpu_s_per_dream_episode"] = cpu / (res["snapshots"] * args.episodes)
    for kind, episodes in (("curve", study.curve_test_episodes), ("select", study.val_episodes * study.snapshots)):
        real = [r.get("cpu_seconds", 0.0) for c, r in records.items() if c.startswith(f"{kind}/")]
        res[f"cpu_s_per_real_{'test' if kind == 'curve' else 'validation'}_episode"] = (
            sum(real) / (len(real) * episodes) if real else None)
    per_run = len(runs[0]["steps"])  # snapshots per run: what one choice costs, in the dream and on 4 real episodes
    res["cpu_s_per_choice"] = {"dream": res["cpu_s_per_dream_episode"] * args.episodes * per_run}
    if res["cpu_s_per_real_validation_episode"] is not None:
        res["cpu_s_per_choice"]["validation-4"] = res["cpu_s_per_real_validation_episode"] * 4 * per_run
    print(json.dumps(res, indent=2))
    if args.out_json:
        args.out_json.write_text(json.dumps({"summary": res, "runs": runs}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
