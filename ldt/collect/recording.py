"""Recording episodes: one rollout in the env, written as a finalized one-episode LeRobotDataset (a part).

The library half of `ldt collect`: the verb's workers (ldt/cli/collect.py) and its datatrove shards
(ldt/collect/shards.py) run the same `worker_init` + `collect_one`, so an episode is the same bytes whichever
path wrote it. Merging the parts into the published dataset is ldt/collect/parts.py.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ldt.collect.encoder import video_encoder
from ldt.core.atomic import rename_once
from ldt.data.contracts import COLLECT_FEATURES, RAW_IMAGE_KEY, ROBOT_TYPE, STATE_KEY, TASK, return_to_go
from ldt.env.factory import FPS, Renderer, car_telemetry, make_env
from ldt.policies import make_policy

@dataclass
class EpisodeResult:
    index: int  # position in the collection plan
    seed: int
    policy_index: int
    ret: float
    frames: int
    seconds: float


def run_episode(env, policy, seed: int) -> dict[str, np.ndarray]:
    """One episode; returns the frame at every step and what followed it, in contract dtypes."""
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    frames, states, actions, rewards = [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        states.append(car_telemetry(env))  # the car at t, as frame t shows it
        action = policy.act(obs, env)  # float32 (3,): stored exactly as the env receives it
        frames.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        policy.observe(float(reward))
        rewards.append(reward)
    n = len(rewards)
    done = np.zeros((n, 1), dtype=bool)
    done[-1] = True
    trunc = np.zeros((n, 1), dtype=bool)
    trunc[-1] = bool(truncated and not terminated)
    rewards_arr = np.asarray(rewards, dtype=np.float32).reshape(n, 1)
    return {
        RAW_IMAGE_KEY: np.stack(frames),
        STATE_KEY: np.stack(states),
        "action": np.stack(actions).astype(np.float32),
        "next.reward": rewards_arr,
        "next.done": done,
        "next.truncated": trunc,
        "return_to_go": return_to_go(np.asarray(rewards, dtype=np.float64)).reshape(n, 1),
        "return": float(np.sum(np.asarray(rewards, dtype=np.float64))),
    }


def quiet_writers() -> None:
    """Silence per-episode encoder statistics and per-row progress bars: the collect bar says it all."""
    import av
    import datasets

    from ldt.core.thirdparty import is_verbose, quiet_video_logs

    av.logging.set_level(None)
    quiet_video_logs()  # FFmpeg's global level: the callback lerobot restores around encoding obeys it
    if not is_verbose():
        datasets.disable_progress_bars()


@contextlib.contextmanager
def skip_noop_image_embedding(features: dict):
    """Within: lerobot's save_episode skips `embed_images`, where it provably changes nothing.

    `embed_images` runs a per-row `datasets.map(embed_table_storage)` over every episode (~30% of an
    episode's write, profiled: ~1.4 CPU s per 1000 frames) that only rewrites `image`-dtype columns;
    ldt's frames are video, so with no image feature the table written is the same (tests/test_collect.py
    checks the parquet is identical). Anything else keeps lerobot's own function.
    """
    from lerobot.datasets import dataset_writer

    if any(f["dtype"] == "image" for f in features.values()) or not hasattr(dataset_writer, "embed_images"):
        yield
        return
    real = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = real


def write_episode_dataset(root: Path, episode: dict[str, np.ndarray], seed: int, policy_index: int,
                          fast_write: bool = True) -> None:
    """One episode as a finalized LeRobotDataset at `root` (which must not exist)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    quiet_writers()
    ds = LeRobotDataset.create(
        repo_id=f"ldt/{root.name}", fps=FPS, features=COLLECT_FEATURES, root=root, robot_type=ROBOT_TYPE,
        use_videos=True, rgb_encoder=video_encoder(),
        # lerobot's batch path (frames to PNG, encoded at save_episode) over its streaming encoder: the
        # streaming one updates quantile stats with every frame's pixels (profiled: ~1.4 CPU s per 1000
        # frames, more than encoding them), the batch one from a sample; the video is the same codec,
        # and the W worker processes, not threads, are what keep the cores busy
        streaming_encoding=False, image_writer_processes=0, image_writer_threads=0,
    )
    seed_arr = np.array([seed], dtype=np.int64)
    pol_arr = np.array([policy_index], dtype=np.int64)
    for t in range(len(episode["action"])):
        ds.add_frame({
            RAW_IMAGE_KEY: episode[RAW_IMAGE_KEY][t],
            STATE_KEY: episode[STATE_KEY][t],
            "action": episode["action"][t],
            "next.reward": episode["next.reward"][t],
            "next.done": episode["next.done"][t],
            "next.truncated": episode["next.truncated"][t],
            "return_to_go": episode["return_to_go"][t],
            "seed": seed_arr,
            "policy_index": pol_arr,
            "task": TASK,
        })
    with skip_noop_image_embedding(COLLECT_FEATURES) if fast_write else contextlib.nullcontext():
        ds.save_episode()
    ds.finalize()


class _Worker:
    """Per-process state: the env and the policies, built once (`worker_init`) and reused across episodes."""

    env = None
    policies: list = []
    parts: Path | None = None


def worker_init(specs: list[str], max_steps: int | None, renderer: Renderer, parts: str) -> None:
    """Build this process's env and policies; episodes are then written as parts under `parts`."""
    import torch

    torch.set_num_threads(1)  # W processes share the cores; one thread each avoids oversubscription
    _Worker.env = make_env(renderer, max_episode_steps=max_steps)
    _Worker.policies = [make_policy(s) for s in specs]
    _Worker.parts = Path(parts)


def collect_one(task: tuple[int, int, int]) -> EpisodeResult:
    """Episode (plan index, seed, policy index) rolled out and written as the part `ep-NNNNNN`."""
    index, seed, policy_index = task
    t0 = time.perf_counter()
    episode = run_episode(_Worker.env, _Worker.policies[policy_index], seed)
    final = _Worker.parts / f"ep-{index:06d}"
    tmp = _Worker.parts / f".tmp-ep-{index:06d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    write_episode_dataset(tmp, episode, seed, policy_index)
    rename_once(tmp, final)  # atomic: the part exists whole or not at all
    return EpisodeResult(index, seed, policy_index, episode["return"], len(episode["action"]),
                         time.perf_counter() - t0)


__all__ = ["EpisodeResult", "run_episode", "write_episode_dataset", "worker_init", "collect_one"]
