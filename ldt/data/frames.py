"""Read a raw dataset's frames episode by episode: one sequential decode of each episode's video span."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd
from ldt.core.progress import progress_bar

from ldt.data.contracts import ContractError, check_frames_feature, frames_key
from ldt.env.factory import ObsTransform
from ldt.core.checked_reads import read_json
from ldt.core.errors import DataError


def dataset_features(root: str | Path) -> dict:
    """The `features` of a LeRobotDataset folder's meta/info.json, without opening the dataset."""

    path = Path(root) / "meta" / "info.json"
    if not path.exists():
        raise ContractError(f"{root}: no meta/info.json; not a LeRobotDataset")
    features = read_json(path).get("features")
    if not isinstance(features, dict):
        raise ContractError(f"{path}: no `features` object; not a LeRobotDataset")
    return features


def split_episodes(num_episodes: int, fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, holdout) episode indices: whole episodes for holdout, at least one when there are two or more,
    never all of them. `ldt train-vae` and `ldt probe` split alike."""
    n_hold = min(max(1, round(num_episodes * fraction)), num_episodes - 1) if num_episodes > 1 else 0
    order = np.random.default_rng(seed).permutation(num_episodes)
    hold = sorted(int(e) for e in order[:n_hold])
    train = sorted(int(e) for e in order[n_hold:])
    return train, hold


def _meta(root: str | Path):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    root = Path(root)
    return LeRobotDatasetMetadata(repo_id=f"local/{root.name}", root=root)


def _unreadable_video(path: Path) -> bool:
    """True when PyAV cannot open and decode `path` to its end: the file, not our code, is at fault."""
    import av

    try:
        with av.open(str(path)) as container:
            for _ in container.decode(video=0):
                pass
    except (av.error.FFmpegError, OSError, ValueError):  # av.InvalidDataError and friends
        return True
    return False


class EpisodeFrames:
    """Frames of one raw LeRobotDataset, decoded an episode at a time (never a seek per frame).

    Each episode's frames sit in one contiguous span of one video file (`meta/episodes`:
    `from_timestamp`); all of its timestamps go to the decoder in one call, which decodes forward
    from the first keyframe, so the cost is one sequential pass over the video.
    """

    def __init__(self, root: str | Path, key: str | None = None, backend: str | None = None,
                 meta=None):
        self.root = Path(root)
        self.meta = meta if meta is not None else _meta(self.root)
        self.key = key or frames_key(self.root)  # observation.image, or the camera `ldt import` chose
        check_frames_feature(self.meta.features, self.key, str(self.root))
        from lerobot.utils.import_utils import get_safe_default_video_backend

        self.backend = backend or get_safe_default_video_backend()
        self.fps = self.meta.fps
        self._timestamps = self._read_timestamps()

    def _read_timestamps(self) -> dict[int, np.ndarray]:
        """Per-episode frame timestamps from the data parquet, in frame order (only two columns read)."""
        files = sorted((self.root / "data").glob("*/*.parquet"))
        if not files:  # a dataset of no episodes: named here, not as pandas' "No objects to concatenate"
            raise ContractError(f"{self.root}: no parquet files under data/ (no episodes to read frames from)")
        parts = [pd.read_parquet(p, columns=["episode_index", "frame_index", "timestamp"]) for p in files]
        df = pd.concat(parts).sort_values(["episode_index", "frame_index"])
        return {int(e): g["timestamp"].to_numpy(np.float64) for e, g in df.groupby("episode_index")}

    @property
    def num_episodes(self) -> int:
        return int(self.meta.total_episodes)

    def episode_length(self, ep: int) -> int:
        return len(self._timestamps[int(ep)])

    def episode(self, ep: int) -> np.ndarray:
        """All frames of episode `ep`: (T, H, W, 3) uint8, in frame_index order."""
        from lerobot.datasets.video_utils import decode_video_frames

        ep = int(ep)
        info = self.meta.episodes[ep]
        path = self.root / self.meta.get_video_file_path(ep, self.key)
        start = float(info[f"videos/{self.key}/from_timestamp"])
        ts = (start + self._timestamps[ep]).tolist()
        # half a frame period: the decoder returns the nearest frame, and frames are 1/fps apart
        try:
            frames = decode_video_frames(path, ts, tolerance_s=0.5 / self.fps, backend=self.backend,
                                         return_uint8=True)
        except Exception as err:  # noqa: BLE001 - the decoders raise many types for a broken file
            if not path.is_file() or _unreadable_video(path):
                raise DataError(f"{path}: unreadable video for episode {ep} "
                                f"({str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__})"
                                ) from None
            raise
        return frames.permute(0, 2, 3, 1).numpy()  # (T, C, H, W) -> (T, H, W, C)

    def iter_episodes(self, episodes: Iterable[int] | None = None, progress: bool = False,
                      desc: str = "decoding episodes") -> Iterator[tuple[int, np.ndarray]]:
        eps = list(range(self.num_episodes) if episodes is None else episodes)
        for ep in progress_bar(eps, desc=desc, unit="ep", disable=not progress):
            yield ep, self.episode(ep)


def load_transformed(source: EpisodeFrames, transform: ObsTransform, episodes: Iterable[int] | None = None,
                     stride: int = 1, progress: bool = True) -> np.ndarray:
    """Decode, transform and cache the frames of `episodes` once: (N, S, S, C) uint8, every `stride`-th frame."""
    eps = list(range(source.num_episodes) if episodes is None else episodes)
    total = sum(len(range(0, source.episode_length(e), stride)) for e in eps)
    out = np.empty((total, *transform.shape), np.uint8)  # preallocated: no list of copies at paper scale
    i = 0
    for _, frames in source.iter_episodes(eps, progress=progress, desc="caching frames"):
        sel = transform(frames[::stride])
        out[i:i + len(sel)] = sel
        i += len(sel)
    return out[:i]
