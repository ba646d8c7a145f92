"""The dataset contracts of docs/datasets.md: raw and latent features, `meta/ldt.json`, and their checks."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import gymnasium
import numpy as np

from ldt.version import __version__
from ldt.env.factory import ACTION_NAMES, FPS, FRAME_SHAPE, TELEMETRY_NAMES, Renderer
from ldt.core.errors import DataError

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
STATE_KEY = "observation.state"

# The car's telemetry (env.car_telemetry). `ldt collect` writes it and `ldt encode` carries it over, so
# lerobot's own policies (which index batch["observation.state"]) train on ldt's datasets. It is optional
# on read: datasets written before it existed stay valid for every ldt stage, which never needs it by
# default; where present it must match this spec.
STATE_FEATURES: dict[str, dict] = {
    STATE_KEY: {"dtype": "float32", "shape": (len(TELEMETRY_NAMES),), "names": list(TELEMETRY_NAMES)},
}

RAW_FEATURES: dict[str, dict] = {
    RAW_IMAGE_KEY: {"dtype": "video", "shape": FRAME_SHAPE, "names": ["height", "width", "channels"]},
    **COMMON_FEATURES,
}


# What `ldt collect` writes: the required raw features and the telemetry.
COLLECT_FEATURES: dict[str, dict] = {**RAW_FEATURES, **STATE_FEATURES}


def latent_features(dim: int, state: bool = False) -> dict[str, dict]:
    """The latent dataset's features; `state=True` adds observation.state (carried over from the source)."""
    return {LATENT_KEY: {"dtype": "float32", "shape": (int(dim),), "names": None}, **COMMON_FEATURES,
            **(STATE_FEATURES if state else {})}


from ldt.core.errors import ContractError  # noqa: E402  (re-exported: the contract checks below raise it)


def _norm_shape(shape) -> tuple:
    return tuple(int(s) for s in shape)


def check_features(actual: dict, expected: dict, where: str, optional: dict | None = None) -> None:
    """Raise ContractError naming the first missing or mismatched feature; `optional` ones may be absent."""
    optional = optional or {}
    for key, spec in {**expected, **{k: v for k, v in optional.items() if k in actual}}.items():
        if key not in actual:
            raise ContractError(f"{where}: missing feature {key!r} (has: {', '.join(sorted(actual))})")
        got = actual[key]
        if got["dtype"] != spec["dtype"]:
            raise ContractError(f"{where}: feature {key!r} has dtype {got['dtype']}, expected {spec['dtype']}")
        if _norm_shape(got["shape"]) != _norm_shape(spec["shape"]):
            raise ContractError(f"{where}: feature {key!r} has shape {tuple(got['shape'])}, "
                                f"expected {tuple(spec['shape'])}")


# meta/ldt.json of a dataset `ldt import` made from someone else's LeRobotDataset: what it came from and which
# columns ldt filled in. Its frames keep the source's camera key and size, and its `observation.state`, if any,
# is the source's own (not the car's telemetry), so the contract checks below take those as they are.
IMPORTED = "imported"


def image_key_of(meta: dict | None) -> str:
    """The video feature holding a raw dataset's frames: `observation.image`, or the camera an import chose."""
    return (meta or {}).get("image_key") or RAW_IMAGE_KEY


def frames_key(root: str | Path) -> str:
    """`image_key_of` for a dataset folder; a LeRobotDataset without meta/ldt.json: `observation.image`."""
    path = Path(root) / LDT_META
    return image_key_of(read_ldt_meta(root)) if path.is_file() else RAW_IMAGE_KEY


def check_frames_feature(features: dict, key: str, where: str) -> None:
    """`key` is a video feature of (H, W, 3) RGB frames: all `train-vae` needs of a dataset."""
    if key not in features:
        cams = sorted(k for k, f in features.items() if f.get("dtype") in ("video", "image"))
        raise ContractError(f"{where}: missing feature {key!r} (its cameras: {', '.join(cams) or 'none'}; "
                            "choose one with --image-key)")
    spec = features[key]
    if spec.get("dtype") != "video":
        raise ContractError(f"{where}: feature {key!r} is stored as {spec.get('dtype')}, not video (lerobot's "
                            "`lerobot-edit-dataset --operation.type convert_to_video` converts it)")
    if len(spec.get("shape", ())) != 3 or int(spec["shape"][-1]) != 3:
        raise ContractError(f"{where}: feature {key!r} has shape {tuple(spec.get('shape', ()))}, "
                            "expected (height, width, 3) RGB")


def check_raw_features(features: dict, where: str, meta: dict | None = None) -> None:
    if meta and meta.get(IMPORTED):
        check_frames_feature(features, image_key_of(meta), where)
        check_features(features, COMMON_FEATURES, where)
        return
    check_features(features, RAW_FEATURES, where, optional=STATE_FEATURES)


def check_latent_features(features: dict, where: str, meta: dict | None = None) -> None:
    if LATENT_KEY not in features:
        raise ContractError(f"{where}: missing feature {LATENT_KEY!r}: not a latent dataset "
                            f"(has: {', '.join(sorted(features))})")
    if len(features[LATENT_KEY]["shape"]) != 1:
        raise ContractError(f"{where}: {LATENT_KEY!r} must be flat (D,), got {tuple(features[LATENT_KEY]['shape'])}")
    optional = {} if meta and meta.get(IMPORTED) else STATE_FEATURES
    check_features(features, latent_features(features[LATENT_KEY]["shape"][0]), where, optional=optional)


def read_ldt_meta(root: str | Path) -> dict:
    path = Path(root) / LDT_META
    if not path.exists():
        raise ContractError(f"{root}: no {LDT_META}; not a dataset written by ldt")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ContractError(f"{path}: corrupt JSON ({err})") from err


def check_ldt_dataset(root: str | Path, kind: str, where: str | None = None) -> dict:
    """The one check every verb that reads an ldt dataset runs; returns its meta/ldt.json.

    The folder's features must meet the `kind` ("raw" or "latent") contract, and meta/ldt.json must
    exist, be of that kind, and hold a policy table `[{"index": 0, "spec": ...}, ...]` that names every
    `policy_index` in the data. lerobot's own editing tools (dataset_tools, lerobot-edit-dataset) drop
    meta/ldt.json: the message says so and names the ldt verbs that keep it.
    """
    root = Path(root)
    where = where or str(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise ContractError(f"{where}: no meta/info.json; not a LeRobotDataset")
    try:
        features = json.loads(info_path.read_text()).get("features")
    except (json.JSONDecodeError, AttributeError) as err:
        raise ContractError(f"{info_path}: not a LeRobotDataset's info.json ({err})") from None
    if not isinstance(features, dict):
        raise ContractError(f"{info_path}: no `features` object; not a LeRobotDataset's info.json")
    if kind not in ("raw", "latent"):
        raise ValueError(f"unknown dataset kind {kind!r}")
    meta = read_ldt_meta(root) if (root / LDT_META).is_file() else None
    if meta is not None and not isinstance(meta, dict):
        raise ContractError(f"{root / LDT_META}: expected a JSON object, got {type(meta).__name__}")
    (check_raw_features if kind == "raw" else check_latent_features)(features, where, meta)
    if meta is None:
        raise ContractError(f"{where}: no {LDT_META} (ldt's policy table and provenance): not written by ldt "
                            "(`ldt import` takes any LeRobotDataset), or edited by a lerobot tool that drops it "
                            "(use `ldt merge` / `ldt split`)")
    if meta.get("kind") != kind:
        raise ContractError(f"{where}: {LDT_META} has kind {meta.get('kind')!r}, expected {kind!r}")
    policies = meta.get("policies")
    if not isinstance(policies, list) or any(not isinstance(p, dict) or p.get("index") != i or "spec" not in p
                                             for i, p in enumerate(policies)):
        raise ContractError(f"{root / LDT_META}: `policies` must be a list of {{index: i, spec: ...}} "
                            "in index order")
    column = read_columns(root, ["policy_index"])["policy_index"]
    if len(column) == 0:  # lerobot's reader fails on it deep in `datasets` (DatasetGenerationError)
        raise DataError(f"{where}: no frames (0 rows in data/); nothing to read")
    used = np.unique(column)
    unknown = sorted(int(i) for i in used if not 0 <= i < len(policies))
    if unknown:
        raise ContractError(f"{where}: policy_index {unknown} not in the {len(policies)} policies of {LDT_META}")
    return meta


def write_ldt_meta(root: str | Path, meta: dict) -> None:
    path = Path(root) / LDT_META
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    tmp.replace(path)  # atomic: a crash never leaves half a file


def base_meta(kind: str, renderer: Renderer | None = None) -> dict:
    """Fields every ldt.json carries: what wrote it and against which env (`renderer`: what drew its frames;
    older datasets carry a boolean flag instead, read by ldt.env.factory.renderer_of_meta)."""
    meta = {
        "kind": kind,
        "ldt_version": __version__,
        "env_id": "CarRacing-v3",
        "gymnasium_version": gymnasium.__version__,
        "fps": FPS,
    }
    if renderer is not None:
        meta["renderer"] = str(Renderer.parse(renderer))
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
    tables = []
    for f in files:
        try:
            tables.append(pq.read_table(f, columns=names))
        except (pa.ArrowInvalid, OSError) as err:  # truncated / not parquet: name the file, not '<Buffer>'
            raise DataError(f"{f}: unreadable parquet file ({str(err).splitlines()[0]})") from None
    table = pa.concat_tables(tables)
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


# What a dataset's content hash covers: its rows, episode index and videos (a latent dataset has no videos;
# the same patterns give it the same hash as its rows alone). The one definition: encode records the
# source's, train-vae and train the dataset they read, push compares them before re-pointing a record.
DATASET_HASH_PATTERNS = ("meta/info.json", "meta/episodes/*/*.parquet", "data/*/*.parquet", "videos/*/*/*.mp4")


def dataset_hash(root: str | Path) -> str:
    """The content hash a dataset folder is pinned by wherever it is recorded as an input."""
    return folder_hash(root, DATASET_HASH_PATTERNS)


def dataset_part_hashes(root: str | Path) -> dict[str, str]:
    """dataset_hash's parts, one hash per pattern that matches a file: where two datasets differ, which part."""
    return {pat: folder_hash(root, (pat,)) for pat in DATASET_HASH_PATTERNS if any(Path(root).glob(pat))}
