"""Per-frame columns beside the ones the window loader reads: `--rtg-column NAME` (a relabelled return-to-go,
`ldt relabel`) for the frames a LatentEpisodes loaded, matched by episode and checked to line up."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ldt.data.contracts import ContractError, read_columns


def load_rtg_column(episodes, name: str, where: str | None = None) -> np.ndarray:
    """Column `name` (float32 (1,)) of the dataset `episodes` (a LatentEpisodes) was read from, for its rows.

    Rows are matched by episode, so any episode filter the loader applied (policies, top %) carries over;
    the frame indices are checked to agree.
    """
    root = Path(episodes.root)
    where = where or str(root)
    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    if name not in features:
        cols = sorted(k for k, f in features.items() if f.get("dtype") == "float32" and list(f["shape"]) == [1])
        raise ContractError(f"{where}: no column {name!r} for --rtg-column (float32 (1,) columns: {', '.join(cols)}; "
                            "`ldt relabel` writes one)")
    spec = features[name]
    if spec.get("dtype") != "float32" or list(spec.get("shape", [])) != [1]:
        raise ContractError(f"{where}: --rtg-column {name!r} has dtype {spec.get('dtype')} shape "
                            f"{tuple(spec.get('shape', []))}, expected float32 (1,)")
    cols = read_columns(root, [name, "episode_index", "frame_index"])
    keep = np.isin(cols["episode_index"], np.unique(episodes.episode_index))
    values = np.ascontiguousarray(cols[name][keep], dtype=np.float32)
    if len(values) != episodes.num_frames or not np.array_equal(cols["frame_index"][keep], episodes.timesteps):
        raise ContractError(f"{where}: column {name!r} does not line up with the loaded frames")
    if not np.all(np.isfinite(values)):
        raise ContractError(f"{where}: column {name!r} holds NaN or inf")
    return values


__all__ = ["load_rtg_column"]
