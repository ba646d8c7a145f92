"""Benchmark `ldt encode`: frames/s of encoding against the raw decode rate of the same dataset, in one run.

    python scripts/bench_encode.py --dataset RAW [--vae CKPT] [--batch-size 256] [--compare-writer 2]
        [--precision fp32|bf16|auto]

(fp32 against bf16 side by side, on the encoder alone: scripts/bench_vae.py.)

Without --vae an untrained `cpu`-preset VAE-GAN is used (speed does not depend on the weights).
--compare-writer K also times the alternative writer (LeRobotDataset.create + add_frame +
save_episode per frame) on K episodes, the path `ldt encode` avoids by using dataset_tools.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--vae", default=None)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    p.add_argument("--compare-writer", type=int, default=0, metavar="K")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    p.add_argument("--precision", default="fp32", help="encoder compute precision (ldt encode's --precision)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from ldt.encode.dataset import encode_dataset
    from ldt.models.encoders import load_encoder
    from ldt.encode.latents import encode_latents
    from ldt.data.frames import EpisodeFrames
    from ldt.hub import resolve_dataset
    from ldt.core.precision import resolve_precision
    from ldt.models.vae import VAEGAN, preset_config

    src = resolve_dataset(args.dataset)
    with tempfile.TemporaryDirectory() as tmp:
        vae = args.vae
        if vae is None:
            vae = str(Path(tmp) / "vae")
            VAEGAN(preset_config("cpu")).save_pretrained(vae)

        frames = EpisodeFrames(src.root)
        n = int(frames.meta.total_frames)
        t = time.perf_counter()
        for _ in frames.iter_episodes(progress=True, desc="raw decode"):
            pass
        decode_s = time.perf_counter() - t

        model, _, _ = load_encoder(vae)
        t = time.perf_counter()
        encode_latents(src.root, model, batch_size=args.batch_size, progress=True,
                       precision=resolve_precision(args.precision, "cpu"))
        latents_s = time.perf_counter() - t

        info = encode_dataset(args.dataset, vae, Path(tmp) / "latent", batch_size=args.batch_size, progress=True,
                              precision=args.precision)

        res = {"frames": n, "episodes": int(frames.num_episodes), "torch_threads": torch.get_num_threads(),
               "precision": info["precision"],
               "decode_fps": n / decode_s, "decode_transform_encode_fps": n / latents_s,
               "encode_end_to_end_fps": n / info["seconds"], "write_seconds": info["write_seconds"]}
        res["ratio_encode_to_decode"] = res["encode_end_to_end_fps"] / res["decode_fps"]

        if args.compare_writer:
            res.update(_time_frame_writer(src.root, model, args.compare_writer, Path(tmp) / "framewise"))

    print(f"frames {n} ({res['episodes']} episodes), torch threads {res['torch_threads']}, "
          f"precision {res['precision']}")
    print(f"raw decode              {res['decode_fps']:9.0f} frames/s")
    print(f"decode+transform+encode {res['decode_transform_encode_fps']:9.0f} frames/s")
    print(f"ldt encode end to end   {res['encode_end_to_end_fps']:9.0f} frames/s "
          f"(dataset_tools write + stats {res['write_seconds']:.1f} s)")
    print(f"ratio encode / decode   {res['ratio_encode_to_decode']:9.3f}")
    if "framewise_write_s_per_1000" in res:
        print(f"add_frame+save_episode writer: {res['framewise_write_s_per_1000']:.2f} s per 1000 frames "
              f"vs dataset_tools {1000 * res['write_seconds'] / n:.2f} s per 1000 frames")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


def _time_frame_writer(root: Path, model, k: int, out: Path) -> dict:
    """The alternative: write K episodes of latents frame by frame through lerobot's writer."""
    import pandas as pd
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.data.contracts import COMMON_FEATURES, LATENT_KEY, TASK, latent_features
    from ldt.data.frames import EpisodeFrames

    frames = EpisodeFrames(root)
    df = pd.concat(pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))).sort_values("index")
    ds = LeRobotDataset.create("local/framewise", fps=frames.fps, features=latent_features(model.latent_dim),
                               root=out, use_videos=False)
    written, secs = 0, 0.0
    for ep in range(min(k, frames.num_episodes)):
        z = model.encode_frames(frames.episode(ep))
        rows = df[df["episode_index"] == ep]
        t = time.perf_counter()
        for i, (_, row) in enumerate(rows.iterrows()):
            item = {key: np.asarray(row[key], dtype=spec["dtype"]).reshape(spec["shape"])
                    for key, spec in COMMON_FEATURES.items()}
            ds.add_frame({**item, LATENT_KEY: z[i], "task": TASK})
        ds.save_episode()
        secs += time.perf_counter() - t
        written += len(rows)
    ds.finalize()
    return {"framewise_write_s_per_1000": 1000 * secs / max(written, 1)}


if __name__ == "__main__":
    main()
