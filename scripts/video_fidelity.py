"""PSNR of decoded dataset frames against the env's own frames, per video encoder setting.

Writes one real CarRacing episode (pursuit driver) into a LeRobotDataset per setting, reads it back
with lerobot's reader and prints PSNR at 96x96 RGB and at the 64x64 grayscale model input.
    python scripts/video_fidelity.py [--steps 300]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ldt.data.contracts import RAW_FEATURES, RAW_IMAGE_KEY, TASK
from ldt.env.factory import FPS, ObsTransform, make_env
from ldt.policies import make_policy


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def rollout(steps: int, seed: int = 7) -> np.ndarray:
    env, pol = make_env(), make_policy("pursuit:skill=0.8")
    obs, _ = env.reset(seed=seed)
    pol.reset(env, seed)
    frames = [obs]
    for _ in range(steps - 1):
        obs, *_ = env.step(pol.act(obs, env))
        frames.append(obs)
    return np.stack(frames)


def measure(frames: np.ndarray, encoder, root: Path) -> tuple[float, float, float, int]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {RAW_IMAGE_KEY: RAW_FEATURES[RAW_IMAGE_KEY]}
    ds = LeRobotDataset.create("ldt/fidelity", fps=FPS, features=feats, root=root, rgb_encoder=encoder)
    for f in frames:
        ds.add_frame({RAW_IMAGE_KEY: f, "task": TASK})
    t0 = time.perf_counter()
    ds.save_episode()
    ds.finalize()
    enc_s = time.perf_counter() - t0
    back = LeRobotDataset("ldt/fidelity", root=root)
    dec = np.stack([(back[i][RAW_IMAGE_KEY].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                    for i in range(len(back))])
    tf = ObsTransform()
    size = sum(p.stat().st_size for p in (root / "videos").rglob("*.mp4"))
    rgb = np.median([psnr(a, b) for a, b in zip(frames, dec)])
    gray = np.median([psnr(tf(a), tf(b)) for a, b in zip(frames, dec)])
    return float(rgb), float(gray), enc_s, size


def main() -> None:
    from lerobot.configs.video import RGBEncoderConfig

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    frames = rollout(args.steps)
    settings = {
        "libsvtav1 yuv420p crf30 (lerobot default)": RGBEncoderConfig(),
        "libsvtav1 yuv420p crf20": RGBEncoderConfig(crf=20),
        "libsvtav1 yuv420p crf10": RGBEncoderConfig(crf=10),
        "h264 yuv444p crf10": RGBEncoderConfig(vcodec="h264", pix_fmt="yuv444p", crf=10, preset="medium"),
        "h264 yuv444p crf0 (lossless)": RGBEncoderConfig(vcodec="h264", pix_fmt="yuv444p", crf=0, preset="medium"),
    }
    print(f"{'setting':45s} {'PSNR 96x96 RGB':>15s} {'PSNR 64x64 gray':>16s} {'encode s':>9s} {'KB/frame':>9s}")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, enc) in enumerate(settings.items()):
            rgb, gray, secs, size = measure(frames, enc, Path(tmp) / f"d{i}")
            print(f"{name:45s} {rgb:15.1f} {gray:16.1f} {secs:9.2f} {size / len(frames) / 1024:9.2f}")


if __name__ == "__main__":
    main()
