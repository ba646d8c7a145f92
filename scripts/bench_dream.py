"""CPU per episode of one latent policy in the world model's dream against the real env (exact renderer + the
VAE-GAN encoder), interleaved round by round in this process so load hits both alike.

    python scripts/bench_dream.py --policy runs/dt --world-model runs/wm [--episodes 16] [--rounds 3]
                                  [--max-steps 1000] [--json F]

Both sides run the way their verbs do: `ldt eval` (one worker, its lockstep envs: ldt.evaluation.loop.evaluate)
and `ldt eval --world-model` (every dream in one batch: ldt.evaluation.dream.dream_evaluate), model and data loads
included. Printed per round: CPU-seconds per episode and per step on each side and their ratio (real / dream);
then the median and the min–max over rounds. A dream ends on predicted termination, on the members' disagreement
or at the step limit, so its episodes are shorter than real ones: the per-step ratio is the cost of the same
work, the per-episode one what a checkpoint choice pays.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
from pathlib import Path


def _cpu() -> float:
    """This process's and its finished children's CPU-seconds (an eval worker, if any, counts too)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _measure(fn) -> tuple[float, dict]:
    t0 = _cpu()
    res = fn()
    return _cpu() - t0, res


def one_round(policy: str, world_model: str, episodes: int, max_steps: int, seed: int) -> dict:
    from ldt.env.factory import Renderer
    from ldt.evaluation.dream import _dream_data, dream_evaluate
    from ldt.evaluation.loop import EvalConfig, evaluate

    _dream_data.cache_clear()  # each round reads the dataset, as one `ldt eval --world-model` call does

    real_cpu, real = _measure(lambda: evaluate(EvalConfig(policy=policy, episodes=episodes, seed=seed,
                                                          renderer=Renderer.EXACT, max_steps=max_steps)))
    dream_cpu, dream = _measure(lambda: dream_evaluate(policy, world_model, episodes=episodes, seed=seed,
                                                       max_steps=max_steps))
    real_steps, dream_steps = sum(real["lengths"]), sum(dream["lengths"])
    return {"real_cpu_per_episode": real_cpu / episodes, "dream_cpu_per_episode": dream_cpu / episodes,
            "real_cpu_per_step": real_cpu / real_steps, "dream_cpu_per_step": dream_cpu / dream_steps,
            "episode_ratio": (real_cpu / episodes) / (dream_cpu / episodes),
            "step_ratio": (real_cpu / real_steps) / (dream_cpu / dream_steps),
            "real_mean_return": real["mean"], "dream_mean_return": dream["mean"],
            "real_mean_length": real_steps / episodes, "dream_mean_length": dream_steps / episodes}


def summarise(rounds: list[dict]) -> dict:
    out = {}
    for key in rounds[0]:
        vals = [r[key] for r in rounds]
        out[key] = {"median": statistics.median(vals), "min": min(vals), "max": max(vals)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", required=True, help="a latent policy checkpoint (dt, bc, a peer)")
    ap.add_argument("--world-model", required=True)
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--max-steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7_000_000, help="real test seeds and dream starts")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # one core per side, as the study's cells run
    rounds = []
    for k in range(args.rounds):
        r = one_round(args.policy, args.world_model, args.episodes, args.max_steps, args.seed + 1000 * k)
        rounds.append(r)
        print(f"round {k}: real {r['real_cpu_per_episode']:.2f} CPU-s/episode ({r['real_mean_length']:.0f} steps), "
              f"dream {r['dream_cpu_per_episode']:.3f} ({r['dream_mean_length']:.0f} steps): "
              f"{r['episode_ratio']:.0f}x per episode, {r['step_ratio']:.0f}x per step")
    s = summarise(rounds)
    print(f"real / dream CPU: {s['episode_ratio']['median']:.0f}x per episode "
          f"[{s['episode_ratio']['min']:.0f}, {s['episode_ratio']['max']:.0f}], {s['step_ratio']['median']:.0f}x per "
          f"step [{s['step_ratio']['min']:.0f}, {s['step_ratio']['max']:.0f}] (median [min, max] over "
          f"{len(rounds)} rounds of {args.episodes} episodes)")
    if args.json:
        args.json.write_text(json.dumps({"rounds": rounds, "summary": s, "args": vars(args)}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
