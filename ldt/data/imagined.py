"""Imagined data (`ldt imagine`): a latent LeRobotDataset whose episodes are a real prefix followed by a world
model's continuation, every frame tagged.

Each episode holds the real frames of a dataset episode up to a start point, then the frames a policy drove in the
world model's dream from there. Two extra columns say which is which: `imagined` (bool) and `uncertainty` (the
ensemble's disagreement at that step; 0 for real frames), and meta/ldt.json's `imagined` records the world model,
the policies and the filter. `return_to_go` is recomputed over the whole episode (real rewards, then predicted
ones). Verbs that need real data (train-world-model, probe, relabel, train without `--imagined`) refuse it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ldt.core.errors import ContractError
from ldt.data.contracts import TASK, base_meta, latent_features, return_to_go, write_ldt_meta

IMAGINED_KEY = "imagined"
UNCERTAINTY_KEY = "uncertainty"


@dataclass
class Segment:
    """One imagined episode: `real` frames of the source episode, then `len(latents) - real` dreamt ones."""

    latents: np.ndarray      # (T, D) float32
    actions: np.ndarray      # (T, 3)
    rewards: np.ndarray      # (T,)
    uncertainty: np.ndarray  # (T,), 0 on the real prefix
    real: int                # how many leading frames are real
    terminated: bool         # the dream ended on predicted termination (else: uncertainty or its horizon)
    seed: int                # the source episode's env seed
    policy_index: int        # into the imagined dataset's policy table (the dreaming policies)


def imagined_features(dim: int) -> dict[str, dict]:
    return {**latent_features(dim), IMAGINED_KEY: {"dtype": "bool", "shape": (1,), "names": None},
            UNCERTAINTY_KEY: {"dtype": "float32", "shape": (1,), "names": None}}


def is_imagined(meta: dict | None) -> bool:
    return bool((meta or {}).get(IMAGINED_KEY))


def require_real(meta: dict | None, where: str, why: str) -> None:
    """One line refusing imagined data where only real data will do (`why`: what needs it)."""
    if is_imagined(meta):
        raise ContractError(f"{where}: holds imagined data (`ldt imagine`: a world model's continuations), and {why} "
                            "needs real episodes")


def write_imagined_dataset(out: Path, segments: list[Segment], dim: int, fps: int, meta: dict) -> dict:
    """The segments as a finalized latent LeRobotDataset at `out` (which must not exist) and its meta/ldt.json."""
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.core.thirdparty import is_verbose

    if not is_verbose():
        datasets.disable_progress_bars()  # a "Map" bar per episode: the verb's last line says what it wrote
    if not segments:
        raise ContractError("no imagined segment to write (the filter kept none: loosen it, or imagine more)")
    ds = LeRobotDataset.create(f"ldt/{Path(out).name}", fps=fps, features=imagined_features(dim), root=out,
                               use_videos=False)
    for seg in segments:
        n = len(seg.latents)
        rtg = return_to_go(seg.rewards.astype(np.float64)).astype(np.float32)
        for t in range(n):
            ds.add_frame({
                "observation.latent": seg.latents[t].astype(np.float32),
                "action": seg.actions[t].astype(np.float32),
                "next.reward": np.array([seg.rewards[t]], np.float32),
                "next.done": np.array([t == n - 1]),
                "next.truncated": np.array([t == n - 1 and not seg.terminated]),
                "return_to_go": rtg[t:t + 1],
                "seed": np.array([seg.seed], dtype=np.int64),
                "policy_index": np.array([seg.policy_index], dtype=np.int64),
                IMAGINED_KEY: np.array([t >= seg.real]),
                UNCERTAINTY_KEY: np.array([seg.uncertainty[t]], np.float32),
                "task": TASK,
            })
        ds.save_episode()
    ds.finalize()
    write_ldt_meta(out, {**base_meta("latent"), **meta, "latent_dim": int(dim)})
    frames = sum(len(s.latents) for s in segments)
    return {"episodes": len(segments), "frames": frames, "imagined_frames": frames - sum(s.real for s in segments)}


__all__ = ["IMAGINED_KEY", "UNCERTAINTY_KEY", "Segment", "imagined_features", "is_imagined", "require_real",
           "write_imagined_dataset"]
