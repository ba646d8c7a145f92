"""Two or more policies driven on the same track side by side: frames every few steps and their steering, gas and
brake over time — where does one policy leave the road that another keeps?

    python scripts/compare_rollouts.py --seed 1131322338 --policy pursuit:skill=0.7 \
        --policy runs/paper-data/runs/e303/dt/seed2/selected --steps 320 --every 20 --out docs/figures/rollouts.png

Each policy runs through `ldt.load_policy` in a plain loop on the env of `--renderer` (exact by default), one
episode on `--seed` cut at `--steps`; the figure's rows are the policies' frames, then one panel per action.
`--vae DIR` adds a row: what a latent policy sees of the first policy's frames (the VAE-GAN's reconstruction of
each, at its own resolution) — is a turn the policy misses in its latent at all?
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def rollout(spec: str, seed: int, steps: int, renderer: str) -> dict:
    import ldt
    from ldt.env.factory import make_env

    policy = ldt.load_policy(spec)
    env = make_env(max_episode_steps=steps, renderer=renderer)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed, env=env)
    reward, done, frames, actions, total = None, False, [], [], 0.0
    while not done:
        frames.append(obs.copy())
        action = policy.select_action(obs, reward)
        actions.append(np.asarray(action, np.float32))
        obs, reward, terminated, truncated, _ = env.step(action)
        total, done = total + float(reward), terminated or truncated
    env.close()
    return {"spec": spec, "frames": np.stack(frames), "actions": np.stack(actions), "return": total,
            "ended": bool(terminated)}


def reconstructions(vae_dir: Path, frames: np.ndarray) -> np.ndarray:
    """decode(encode(frame)) of each frame, grey frames as RGB, resized to the env frame for the figure."""
    from PIL import Image

    from ldt.models.vae import VAEGAN

    vae = VAEGAN.from_pretrained(str(vae_dir))
    rec = vae.decode_latents(vae.encode_frames(frames))
    rec = np.repeat(rec, 3, axis=-1) if rec.shape[-1] == 1 else rec
    size = frames.shape[1:3][::-1]
    return np.stack([np.asarray(Image.fromarray(r).resize(size, Image.NEAREST)) for r in rec])


def plot(runs: list[dict], every: int, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = max(len(r["frames"]) for r in runs)
    shown = list(range(0, steps, every))
    fig = plt.figure(figsize=(max(8, len(shown) * 0.9), 1.0 * len(runs) + 5.0))
    grid = fig.add_gridspec(len(runs) + 3, 1, height_ratios=[1.0] * len(runs) + [1.3] * 3)
    blank = np.zeros_like(runs[0]["frames"][0])
    for i, r in enumerate(runs):
        ax = fig.add_subplot(grid[i])
        ax.imshow(np.concatenate([r["frames"][t] if t < len(r["frames"]) else blank for t in shown], axis=1))
        ax.set_xticks([(k + 0.5) * blank.shape[1] for k in range(len(shown))], [str(t) for t in shown], fontsize=6)
        ax.set_yticks([])
        end = "left the field" if r["ended"] else "still driving"
        ax.set_title(r["spec"] if r["actions"] is None else
                     f"{r['spec']}: return {r['return']:.0f} in {len(r['frames'])} steps ({end})", fontsize=8)
    for j, name in enumerate(("steer", "gas", "brake")):
        ax = fig.add_subplot(grid[len(runs) + j])
        for r in (r for r in runs if r["actions"] is not None):  # a reconstruction row has no actions
            ax.plot(r["actions"][:, j], lw=0.8, label=r["spec"])
        ax.set_ylabel(name, fontsize=8)
        ax.set_xlim(0, steps)
        if j == 0:
            ax.legend(fontsize=6)
    fig.axes[-1].set_xlabel("step")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", action="append", required=True, help="a policy spec (repeat: 2 or more)")
    parser.add_argument("--seed", type=int, required=True, help="the env seed (the track)")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--every", type=int, default=20, help="one frame shown per this many steps")
    parser.add_argument("--renderer", choices=["exact", "fast", "stock"], default="exact")
    parser.add_argument("--vae", type=Path, default=None, help="a VAE-GAN folder: add its reconstructions")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if len(args.policy) < 2:
        parser.error("give two or more --policy to compare")
    runs = [rollout(spec, args.seed, args.steps, args.renderer) for spec in args.policy]
    if args.vae:
        first = runs[0]
        runs.insert(1, {**first, "spec": f"{args.vae.name} reconstruction of {first['spec']}",
                        "frames": reconstructions(args.vae, first["frames"]), "actions": None})
    plot(runs, args.every, args.out)
    for r in (r for r in runs if r["actions"] is not None):
        steer = np.abs(r["actions"][:, 0])
        print(f"{r['spec']}: return {r['return']:.1f}, {len(r['frames'])} steps, |steer| mean {steer.mean():.3f} "
              f"max {steer.max():.3f}")
    print(f"[compare_rollouts] {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
