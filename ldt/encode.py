"""`ldt encode`: a raw dataset through the VAE-GAN encoder into the latent derivative dataset of DESIGN.md."""

from __future__ import annotations

import argparse
import os
import shutil
import string
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ldt.contracts import (LATENT_KEY, RAW_IMAGE_KEY, ContractError, base_meta, check_raw_features, folder_hash,
                           latent_features, read_ldt_meta, write_ldt_meta)

CARD_TEMPLATE = Path(__file__).resolve().parent.parent / "datasets_cards" / "latent_dataset_card.md"
SOURCE_HASH_PATTERNS = ("meta/info.json", "meta/episodes/*/*.parquet", "data/*/*.parquet", "videos/*/*/*.mp4")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, help="raw dataset: Hub id or local folder")
    parser.add_argument("--vae", required=True, help="VAE-GAN checkpoint: Hub id or local folder")
    parser.add_argument("--out", required=True, type=Path, help="latent dataset folder to write (must not exist)")
    parser.add_argument("--batch-size", type=int, default=256, help="frames per encoder forward pass")
    parser.add_argument("--repo-id", default=None,
                        help="repo id recorded in the new dataset (default: local/<out name>)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (1 avoids OpenMP thrashing on a shared, loaded machine)")


def run(args: argparse.Namespace) -> int:
    import torch

    from ldt.cli import CliError

    threads = torch.get_num_threads()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        info = encode_dataset(args.dataset, args.vae, args.out, batch_size=args.batch_size,
                              repo_id=args.repo_id, device=args.device)
    except (ContractError, FileNotFoundError, FileExistsError, ValueError) as err:
        raise CliError(str(err)) from None
    finally:
        torch.set_num_threads(threads)
    print(f"encoded {info['frames']} frames of {info['episodes']} episodes to D={info['latent_dim']} latents "
          f"in {info['seconds']:.1f} s ({info['frames'] / max(info['seconds'], 1e-9):.0f} frames/s) -> {args.out}")
    return 0


def load_vae(vae: str, device: str | None = None):
    """Resolve and load a VAE-GAN checkpoint; returns (model, Resolved, folder hash)."""
    import json

    import torch

    from ldt.hub import resolve_checkpoint
    from ldt.vae import VAEGAN

    resolved = resolve_checkpoint(vae)
    cfg_path = resolved.root / "config.json"
    if not cfg_path.exists():
        raise ContractError(f"VAE checkpoint {vae}: no config.json")
    model_type = json.loads(cfg_path.read_text()).get("model_type")
    if model_type != "vaegan":
        raise ContractError(f"VAE checkpoint {vae}: model_type is {model_type!r}, expected 'vaegan'")
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    model = VAEGAN.from_pretrained(str(resolved.root), strict=True).to(device).eval()
    return model, resolved, folder_hash(resolved.root)


def encode_latents(source_root: Path, model, batch_size: int = 256, progress: bool = True) -> np.ndarray:
    """Posterior means of every frame, (N, D) float32, row i = the frame with global `index` i."""
    from ldt.frames import EpisodeFrames

    frames = EpisodeFrames(source_root)
    n = int(frames.meta.total_frames)
    out = np.empty((n, model.latent_dim), np.float32)
    for ep, video in frames.iter_episodes(progress=progress, desc="encoding episodes"):
        info = frames.meta.episodes[ep]
        lo, hi = int(info["dataset_from_index"]), int(info["dataset_to_index"])
        if hi - lo != len(video):
            raise ContractError(f"{source_root}: episode {ep} has {hi - lo} rows but {len(video)} video frames")
        out[lo:hi] = model.encode_frames(video, batch_size=batch_size)
    return out


def _parquet_row_order(root: Path) -> np.ndarray:
    """Global `index` of each data row in the order lerobot's dataset_tools walks the parquet files."""
    idx = np.concatenate([pd.read_parquet(p, columns=["index"])["index"].to_numpy()
                          for p in sorted((root / "data").glob("*/*.parquet"))])
    if not np.array_equal(np.sort(idx), np.arange(len(idx))):
        raise ContractError(f"{root}: data rows' `index` is not 0..N-1")
    return idx


def _drop_image_episode_columns(root: Path) -> None:
    """dataset_tools copies meta/episodes whole; drop the removed video's location and stats columns."""
    stale = (f"videos/{RAW_IMAGE_KEY}/", f"stats/{RAW_IMAGE_KEY}/")
    for p in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        df = pd.read_parquet(p)
        keep = [c for c in df.columns if not c.startswith(stale)]
        if len(keep) != len(df.columns):
            df[keep].to_parquet(p, index=False)


def policy_table(root: Path, policies: list[dict]) -> str:
    """Markdown rows: episodes per behaviour policy with mean ± std return."""
    df = pd.concat([pd.read_parquet(p, columns=["episode_index", "next.reward", "policy_index"])
                    for p in sorted((root / "data").glob("*/*.parquet"))])
    per_ep = df.groupby("episode_index").agg(ret=("next.reward", "sum"), pol=("policy_index", "first"))
    specs = {int(p.get("index", i)): p.get("spec", "?") for i, p in enumerate(policies)}
    rows = []
    for pol, g in per_ep.groupby("pol"):
        rows.append(f"| {int(pol)} | `{specs.get(int(pol), '?')}` | {len(g)} | "
                    f"{g['ret'].mean():.1f} ± {g['ret'].std(ddof=0):.1f} |")
    return "\n".join(rows)


def encode_dataset(dataset: str, vae: str, out: str | Path, batch_size: int = 256, repo_id: str | None = None,
                   device: str | None = None, progress: bool = True) -> dict:
    """Write the latent derivative of raw `dataset` encoded with `vae` to `out`; returns a summary."""
    from lerobot.datasets.dataset_tools import modify_features, recompute_stats
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.frames import dataset_features
    from ldt.hub import resolve_dataset

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"--out {out} already exists; choose a new folder")
    src = resolve_dataset(dataset)
    where = f"dataset {src.repo_id}"
    check_raw_features(dataset_features(src.root), where=where)
    src_meta = read_ldt_meta(src.root)
    if src_meta.get("kind") != "raw":
        raise ContractError(f"{where}: meta/ldt.json kind is {src_meta.get('kind')!r}, expected 'raw'")
    model, enc, enc_hash = load_vae(vae, device)
    repo_id = repo_id or f"local/{out.name}"

    t0 = time.time()
    latents = encode_latents(src.root, model, batch_size=batch_size, progress=progress)  # (N, D) by index
    order = _parquet_row_order(src.root)
    encode_s = time.time() - t0

    # Write next to --out and rename at the end: a crash never leaves half a dataset at --out.
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        source_ds = LeRobotDataset(f"local/{src.root.name}" if src.local else src.repo_id, root=src.root,
                                   revision=src.revision)
        spec = latent_features(model.latent_dim)[LATENT_KEY]
        # dataset_tools rewrites each parquet file once with the column added and the video dropped:
        # far cheaper than re-adding every frame through save_episode (NOTES: ~1.2 s per 1000 frames).
        new = modify_features(source_ds, add_features={LATENT_KEY: (latents[order], dict(spec))},
                              remove_features=[RAW_IMAGE_KEY], output_dir=tmp, repo_id=repo_id)
        recompute_stats(new)  # modify_features writes no stats for an added feature
        _drop_image_episode_columns(tmp)
        meta = {
            **base_meta("latent"),
            "latent_dim": int(model.latent_dim),
            "latent_shape": list(model.latent_shape),
            "transform": model.transform.to_dict(),
            "source": {"repo_id": src.repo_id, "revision": src.revision,
                       "content_hash": folder_hash(src.root, SOURCE_HASH_PATTERNS)},
            "encoder": {"repo_id": enc.repo_id, "revision": enc.revision, "hash": enc_hash},
            "policies": src_meta.get("policies", []),
        }
        for key in ("seeds", "fast_env"):
            if key in src_meta:
                meta[key] = src_meta[key]
        write_ldt_meta(tmp, meta)
        write_card(tmp, repo_id, meta, new.meta.total_episodes, new.meta.total_frames)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"frames": int(len(latents)), "episodes": int(new.meta.total_episodes), "latent_dim": model.latent_dim,
            "seconds": time.time() - t0, "encode_seconds": encode_s, "write_seconds": time.time() - t0 - encode_s}


def write_card(root: Path, repo_id: str, meta: dict, episodes: int, frames: int) -> None:
    if not CARD_TEMPLATE.exists():
        raise FileNotFoundError(f"dataset card template {CARD_TEMPLATE} is missing")
    t = meta["transform"]
    c, h, w = meta["latent_shape"]
    text = string.Template(CARD_TEMPLATE.read_text()).substitute(
        repo_id=repo_id,
        source_repo_id=meta["source"]["repo_id"],
        source_revision=meta["source"]["revision"] or "local folder",
        source_hash=meta["source"]["content_hash"],
        encoder_repo_id=meta["encoder"]["repo_id"],
        encoder_hash=meta["encoder"]["hash"],
        latent_dim=meta["latent_dim"],
        latent_shape=f"{c}×{h}×{w}",
        transform=f"{t['size']}×{t['size']} {'grayscale' if t['grayscale'] else 'RGB'}",
        episodes=episodes,
        frames=frames,
        fps=meta["fps"],
        env_id=meta["env_id"],
        ldt_version=meta["ldt_version"],
        policy_rows=policy_table(root, meta["policies"]) or "| – | – | 0 | – |",
        size_category=_size_category(frames),
    )
    (root / "README.md").write_text(text)


def _size_category(n: int) -> str:
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"), (1_000_000, "100K<n<1M")):
        if n < limit:
            return name
    return "1M<n<10M"
