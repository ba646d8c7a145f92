"""Windows/s of ldt's window loader vs lerobot's LeRobotDataset + delta_timestamps, and vs the trainer's rate.

One run on one latent dataset (made here unless --dataset is given: --episodes x --frames frames of
D-dim latents, written with LeRobotDataset.create). It also checks that both loaders return the
same windows (states, actions, return-to-go, padding) before timing them.

    python scripts/bench_loader.py [--episodes 20] [--frames 1000] [--dim 256] [--context 20]
                                   [--keep DIR] [--dataset DIR] [--lerobot-seconds 20] [--workers 0]
                                   [--threads N] [--json F]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def write_dataset(root: Path, episodes: int, frames: int, dim: int, seed: int = 0) -> Path:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm.auto import tqdm

    from ldt.data.contracts import TASK, base_meta, latent_features, return_to_go, write_ldt_meta

    rng = np.random.default_rng(seed)
    ds = LeRobotDataset.create("bench/latent", fps=50, features=latent_features(dim), root=root, use_videos=False)
    for e in tqdm(range(episodes), desc="writing latent dataset", unit="episode"):
        states = rng.normal(size=(frames, dim)).astype(np.float32)
        actions = rng.uniform(0, 1, size=(frames, 3)).astype(np.float32)
        rewards = rng.normal(size=frames).astype(np.float32)
        rtg = return_to_go(rewards)
        for t in range(frames):
            ds.add_frame({"observation.latent": states[t], "action": actions[t], "next.reward": rewards[t:t + 1],
                          "next.done": np.array([t == frames - 1]), "next.truncated": np.array([False]),
                          "return_to_go": rtg[t:t + 1], "seed": np.array([e], np.int64),
                          "policy_index": np.array([e % 3], np.int64), "task": TASK})
        ds.save_episode()
    ds.finalize()
    write_ldt_meta(root, {**base_meta("latent"), "latent_dim": dim, "encoder": {"repo_id": "bench/vae", "hash": "0"},
                          "transform": {"name": "resize_gray", "size": 64, "grayscale": True},
                          "policies": [{"index": i, "spec": "random"} for i in range(3)]})
    return root


def lerobot_dataset(root: Path, context: int):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.data.contracts import LATENT_KEY

    deltas = [(i - (context - 1)) / 50 for i in range(context)]  # K steps ending at "now", at 50 fps
    return LeRobotDataset("bench/latent", root=root,
                          delta_timestamps={LATENT_KEY: deltas, "action": deltas, "return_to_go": deltas})


def check_same_windows(ldt_eps, lr_ds, context: int, n: int = 20) -> None:
    """Both loaders agree on the windows' unpadded contents (lerobot repeats edge frames where ldt zeros)."""
    from ldt.data.contracts import LATENT_KEY

    rng = np.random.default_rng(1)
    rows = np.concatenate([[0, 1, context - 2], rng.integers(0, ldt_eps.num_frames, n)])
    ours = ldt_eps.windows(rows, context)
    for j, row in enumerate(rows):
        item = lr_ds[int(row)]
        real = ~item[f"{LATENT_KEY}_is_pad"].numpy()
        assert np.array_equal(real, ours["mask"][j]), f"padding differs at row {row}"
        np.testing.assert_array_equal(item[LATENT_KEY].numpy()[real], ours["states"][j][real])
        np.testing.assert_array_equal(item["action"].numpy()[real], ours["actions"][j][real])
        np.testing.assert_array_equal(item["return_to_go"].numpy().reshape(-1)[real],
                                      ours["returns_to_go"][j, :, 0][real])


def rate_ldt(eps, batch_size: int, context: int, seconds: float) -> float:
    rng = np.random.default_rng(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        eps.sample(rng, batch_size, context, as_torch=True)
        n += batch_size
    return n / (time.perf_counter() - t0)


def rate_lerobot(lr_ds, batch_size: int, seconds: float, workers: int) -> float:
    loader = torch.utils.data.DataLoader(lr_ds, batch_size=batch_size, shuffle=True, num_workers=workers)
    n, t0 = 0, time.perf_counter()
    for batch in loader:
        n += len(batch["index"])
        if time.perf_counter() - t0 >= seconds:
            break
    return n / (time.perf_counter() - t0)


def rate_trainer(eps, batch_size: int, context: int, steps: int) -> float:
    """Samples/s one DT training step consumes (the paper's size), with data already in memory."""
    from ldt.models.dt import DecisionTransformer, DTConfig

    model = DecisionTransformer(DTConfig(state_dim=eps.latent_dim, context=context))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = eps.sample(np.random.default_rng(0), batch_size, context, as_torch=True)
    model.train()
    for i in range(steps + 2):
        if i == 2:
            t0 = time.perf_counter()
        loss = model.head.loss(model(batch), batch["actions"], batch["mask"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps * batch_size / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    from ldt.data.windows import LatentEpisodes

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", help="an existing latent dataset folder (else one is written)")
    p.add_argument("--keep", help="write the dataset here and keep it (reused when it exists)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--dim", type=int, default=256)
    p.add_argument("--context", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--ldt-seconds", type=float, default=5.0)
    p.add_argument("--lerobot-seconds", type=float, default=20.0)
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers for lerobot's reader")
    p.add_argument("--trainer-steps", type=int, default=10)
    p.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    p.add_argument("--json")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    tmp = None
    if args.dataset:
        root = Path(args.dataset)
    else:
        root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_loader_")) / "latent"
        tmp = None if args.keep else root.parent
        if not (root / "meta" / "info.json").exists():
            write_dataset(root, args.episodes, args.frames, args.dim)
    try:
        t0 = time.perf_counter()
        eps = LatentEpisodes.load(str(root))
        load_s = time.perf_counter() - t0
        lr_ds = lerobot_dataset(root, args.context)
        check_same_windows(eps, lr_ds, args.context)
        print(f"dataset: {eps.num_episodes} episodes, {eps.num_frames} frames, D={eps.latent_dim}; "
              f"ldt load {load_s:.2f} s; both loaders return identical windows", flush=True)
        r_ldt = rate_ldt(eps, args.batch_size, args.context, args.ldt_seconds)
        print(f"ldt windows:          {r_ldt:12,.0f} windows/s", flush=True)
        r_lr = rate_lerobot(lr_ds, args.batch_size, args.lerobot_seconds, args.workers)
        print(f"lerobot (workers={args.workers}):  {r_lr:12,.0f} windows/s", flush=True)
        r_tr = rate_trainer(eps, args.batch_size, args.context, args.trainer_steps)
        print(f"DT trainer consumes:  {r_tr:12,.0f} samples/s", flush=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    result = {"frames": eps.num_frames, "episodes": eps.num_episodes, "dim": eps.latent_dim, "context": args.context,
              "batch_size": args.batch_size, "threads": torch.get_num_threads(), "ldt_windows_per_s": r_ldt,
              "lerobot_windows_per_s": r_lr, "lerobot_workers": args.workers, "trainer_samples_per_s": r_tr,
              "ldt_over_lerobot": r_ldt / r_lr, "ldt_over_trainer": r_ldt / r_tr}
    print(f"\nldt / lerobot: {r_ldt / r_lr:,.0f}x   ldt / trainer: {r_ldt / r_tr:,.0f}x  "
          f"(goals: >= 1000x and >= 10x)")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
