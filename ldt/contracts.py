"""The dataset contracts of DESIGN.md: raw and latent features, `meta/ldt.json`, and their checks."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import gymnasium
import numpy as np

import ldt
from ldt.env import ACTION_NAMES, FPS, FRAME_SHAPE

LDT_META = "meta/ldt.json"
TASK = "drive a lap of CarRacing"  # lerobot wants a task string per frame; ours is always the same
ROBOT_TYPE = "carracing"

# Columns shared by the raw and latent datasets, besides the observation.
COMMON_FEATURES: dict[str, dict] = {
    "action": {"dtype": "float32", "shape": (3,), "names": list(ACTION_NAMES)},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "next.truncated": {"dtype": "bool", "shape": (1,), "names": None},
    "return_to_go": {"dtype": "float32", "shape": (1,), "names": None},
    "seed": {"dtype": "int64", "shape": (1,), "names": None},
    "policy_index": {"dtype": "int64", "shape": (1,), "names": None},
}
RAW_IMAGE_KEY = "observation.image"
LATENT_KEY = "observation.latent"

RAW_FEATURES: dict[str, dict] = {
    RAW_IMAGE_KEY: {"dtype": "video", "shape": FRAME_SHAPE, "names": ["height", "width", "channels"]},
    **COMMON_FEATURES,
}


def latent_features(dim: int) -> dict[str, dict]:
    return {LATENT_KEY: {"dtype": "float32", "shape": (int(dim),), "names": None}, **COMMON_FEATURES}


from ldt.errors import ContractError  # noqa: E402  (re-exported: the contract checks below raise it)


def _norm_shape(shape) -> tuple:
    return tuple(int(s) for s in shape)


def check_features(actual: dict, expected: dict, where: str) -> None:
    """Raise ContractError naming the first missing or mismatched feature."""
    for key, spec in expected.items():
        if key not in actual:
            raise ContractError(f"{where}: missing feature {key!r} (has: {', '.join(sorted(actual))})")
        got = actual[key]
        if got["dtype"] != spec["dtype"]:
            raise ContractError(f"{where}: feature {key!r} has dtype {got['dtype']}, expected {spec['dtype']}")
        if _norm_shape(got["shape"]) != _norm_shape(spec["shape"]):
            raise ContractError(f"{where}: feature {key!r} has shape {tuple(got['shape'])}, "
                                f"expected {tuple(spec['shape'])}")


def check_raw_features(features: dict, where: str) -> None:
    check_features(features, RAW_FEATURES, where)


def check_latent_features(features: dict, where: str) -> None:
    if LATENT_KEY not in features:
        raise ContractError(f"{where}: missing feature {LATENT_KEY!r}: not a latent dataset "
                            f"(has: {', '.join(sorted(features))})")
    if len(features[LATENT_KEY]["shape"]) != 1:
        raise ContractError(f"{where}: {LATENT_KEY!r} must be flat (D,), got {tuple(features[LATENT_KEY]['shape'])}")
    check_features(features, latent_features(features[LATENT_KEY]["shape"][0]), where)


def read_ldt_meta(root: str | Path) -> dict:
    path = Path(root) / LDT_META
    if not path.exists():
        raise ContractError(f"{root}: no {LDT_META}; not a dataset written by ldt")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ContractError(f"{path}: corrupt JSON ({err})") from err


def write_ldt_meta(root: str | Path, meta: dict) -> None:
    path = Path(root) / LDT_META
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)  # atomic: a crash never leaves half a file


def base_meta(kind: str, fast_env: bool | None = None) -> dict:
    """Fields every ldt.json carries: what wrote it and against which env."""
    meta = {
        "kind": kind,
        "ldt_version": ldt.__version__,
        "env_id": "CarRacing-v3",
        "gymnasium_version": gymnasium.__version__,
        "fps": FPS,
    }
    if fast_env is not None:
        meta["fast_env"] = bool(fast_env)
    return meta


def return_to_go(rewards: np.ndarray) -> np.ndarray:
    """Undiscounted sum of rewards from t to the episode's end: a reversed cumulative sum."""
    # accumulate in float64 so long episodes do not drift, then store float32
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    return np.cumsum(r[::-1])[::-1].astype(np.float32)


def read_columns(root: str | Path, columns: list[str]) -> dict[str, np.ndarray]:
    """Columns of a finalized dataset's parquet files (no video decoding), rows in `index` order.

    Scalars and shape-(1,) features come back (N,), wider features (N, width).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise ContractError(f"{root}: no parquet files under data/")
    names = list(dict.fromkeys(["index", *columns]))
    table = pa.concat_tables([pq.read_table(f, columns=names) for f in files])
    out = {}
    for name in names:
        col = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
            arr = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)  # (N, width)
            out[name] = arr[:, 0] if arr.shape[1] == 1 else arr
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    if np.any(np.diff(out["index"]) < 0):
        order = np.argsort(out["index"], kind="stable")
        out = {k: v[order] for k, v in out.items()}
    return {k: out[k] for k in columns}


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def folder_hash(root: str | Path, patterns: tuple[str, ...] = ("*.safetensors", "*.zip", "config.json")) -> str:
    """Content hash of a checkpoint folder's weight and config files, to pin an encoder or policy."""
    root = Path(root)
    h = hashlib.sha256()
    files = sorted({p for pat in patterns for p in root.glob(pat) if p.is_file()})
    if not files:
        raise ContractError(f"{root}: no checkpoint files ({', '.join(patterns)}) to hash")
    for p in files:
        h.update(p.name.encode())
        h.update(sha256_file(p).encode())
    return h.hexdigest()
