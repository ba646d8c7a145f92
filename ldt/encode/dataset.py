"""A raw dataset encoded into its latent derivative dataset (observation.latent in place of the video)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

from ldt.core.atomic import atomic_dir
from ldt.cards.datasets import write_latent_card
from ldt.env.factory import renderer_of_meta
from ldt.data.contracts import (IMPORTED, LATENT_KEY, ContractError, base_meta, check_ldt_dataset, dataset_hash,
                           latent_features, write_ldt_meta)
from ldt.encode.shards import EncodeShard, encode_sharded
from ldt.models.encoders import load_encoder
from ldt.data.frames import EpisodeFrames
from ldt.hub import resolve_dataset
from ldt.encode.latents import device_of, encode_latents
from ldt.core.precision import resolve_precision
from ldt.core.runs import claim, write_marker
from ldt.core.thirdparty import quiet_lerobot_bars



def _parquet_row_order(root: Path) -> np.ndarray:
    """Global `index` of each data row in the order lerobot's dataset_tools walks the parquet files."""
    idx = np.concatenate([pd.read_parquet(p, columns=["index"])["index"].to_numpy()
                          for p in sorted((root / "data").glob("*/*.parquet"))])
    if not np.array_equal(np.sort(idx), np.arange(len(idx))):
        raise ContractError(f"{root}: data rows' `index` is not 0..N-1")
    return idx


def _drop_image_episode_columns(root: Path, keys: list[str]) -> None:
    """dataset_tools copies meta/episodes whole; drop the removed videos' location and stats columns."""
    stale = tuple(f"{kind}/{key}/" for key in keys for kind in ("videos", "stats"))
    for p in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        df = pd.read_parquet(p)
        keep = [c for c in df.columns if not c.startswith(stale)]
        if len(keep) != len(df.columns):
            df[keep].to_parquet(p, index=False)


def encode_dataset(dataset: str, vae: str, out: str | Path, batch_size: int = 256, repo_id: str | None = None,
                   device: str | None = None, progress: bool = True, precision: str = "auto",
                   engine=None) -> dict:
    """Write the latent derivative of raw `dataset` encoded with `vae` to `out`; returns a summary."""
    from lerobot.datasets.dataset_tools import modify_features, recompute_stats  # lazy: lerobot is slow to import
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = Path(out)
    # --out is owned (ldt.core.runs): refused if it holds anything; a killed run's `.OUT.tmp-PID` is removed
    claim(out, "encode", resume=False, create=False)
    src = resolve_dataset(dataset)
    where = f"dataset {src.repo_id}"
    src_meta = check_ldt_dataset(src.root, "raw", where)
    model, enc, enc_hash = load_encoder(vae, device)
    repo_id = repo_id or f"local/{out.name}"

    t0 = time.time()
    precision = resolve_precision(precision, device_of(model))
    if engine is not None and engine.sharded:
        latents = _encode_sharded(engine, src, vae, out, batch_size, device, precision, model.latent_dim)
        if latents is None:
            return {"submitted": True}  # to Slurm: the same command, rerun, writes the dataset
    else:
        latents = encode_latents(src.root, model, batch_size=batch_size, progress=progress,
                                 precision=precision)  # (N, D) by index
    order = _parquet_row_order(src.root)
    encode_s = time.time() - t0

    # Written next to --out and swapped in at the end (ldt.core.runs): a crash never leaves half a dataset at --out.
    with atomic_dir(out, create=False) as tmp:
        source_ds = LeRobotDataset(f"local/{src.root.name}" if src.local else src.repo_id, root=src.root,
                                   revision=src.revision)
        spec = latent_features(model.latent_dim)[LATENT_KEY]
        # dataset_tools rewrites each parquet file once with the column added and the video dropped:
        # far cheaper than re-adding every frame through save_episode (NOTES: ~1.2 s per 1000 frames).
        # every camera goes (an imported dataset may have several): a latent dataset holds no video
        cameras = [k for k, f in source_ds.meta.features.items() if f["dtype"] in ("video", "image")]
        with quiet_lerobot_bars():
            new = modify_features(source_ds, add_features={LATENT_KEY: (latents[order], dict(spec))},
                                  remove_features=cameras, output_dir=tmp, repo_id=repo_id)
        recompute_stats(new)  # modify_features writes no stats for an added feature
        _drop_image_episode_columns(tmp, cameras)
        meta = _latent_meta(src, src_meta, model, enc, enc_hash, precision)
        write_ldt_meta(tmp, meta)
        write_latent_card(tmp, repo_id, meta, new.meta.total_episodes, new.meta.total_frames)
        write_marker(tmp, "encode")
    if engine is not None and engine.sharded:  # the dataset is in place: its shards are spent
        import shutil

        shutil.rmtree(out.resolve().with_name(out.name + ".shards"), ignore_errors=True)
    return {"frames": int(len(latents)), "episodes": int(new.meta.total_episodes), "latent_dim": model.latent_dim,
            "seconds": time.time() - t0, "encode_seconds": encode_s, "write_seconds": time.time() - t0 - encode_s,
            "precision": precision}


def _latent_meta(src, src_meta: dict, model, enc, enc_hash: str, precision: str) -> dict:
    """meta/ldt.json of the latent dataset: the encoder's shape and transform, and both inputs by hash."""
    meta = {
        **base_meta("latent"),
        "latent_dim": int(model.latent_dim),
        "latent_shape": list(model.latent_shape),
        "transform": model.transform.to_dict(),
        # a local input by its absolute path (and `local: true`), so the record holds from any working folder
        "source": {**src.record(), "content_hash": dataset_hash(src.root)},
        "encoder": enc.record(enc_hash),
        "encode_precision": precision,  # the latents are float32 either way; bf16 computed them in bf16
        "policies": src_meta.get("policies", []),
    }
    if "seeds" in src_meta:
        meta["seeds"] = src_meta["seeds"]
    if src_meta.get(IMPORTED):  # someone else's data: its fps and provenance, and its own observation.state
        meta.update(fps=src_meta["fps"], imported=src_meta[IMPORTED])
    meta["renderer"] = str(renderer_of_meta(src_meta))  # an older source's flag is carried as its renderer
    return meta


def _encode_sharded(engine, src, vae: str, out: Path, batch_size: int, device, precision: str, latent_dim: int):
    """The latents from episode-range shards run as datatrove tasks (ldt.encode.shards)."""
    meta = EpisodeFrames(src.root).meta
    shards = out.resolve().with_name(out.name + ".shards")
    job = EncodeShard(str(src.root), vae, int(meta.total_episodes), batch_size, device, precision, str(shards))
    plan = {"source": str(src.root), "vae": vae, "batch_size": batch_size, "precision": precision,
            "source_hash": dataset_hash(src.root)}
    return encode_sharded(engine, job, plan, int(meta.total_frames), latent_dim)
