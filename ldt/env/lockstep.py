"""Episodes of one policy on B environments stepped in lockstep: one batched policy call per step serves all.

Each env is reset with its own seed and each policy slot keeps its own state, so a deterministic policy gives
the same return per seed whatever B is. `ldt eval` (ldt/evaluation/loop.py), its datatrove shards
(ldt/evaluation/shards.py), the Python API's tests and the LeRobot plugin's all run episodes through
`run_lockstep`.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from ldt.env.factory import FPS


class _Slots:
    """B concurrent episodes of one policy: `reset(i, env, seed)`, `act(slots, obs, envs)`, `observe(slots, r)`.

    A policy with batched inference (`start_batch`, e.g. LatentPolicy) serves every slot in one call; any
    other gets an independent copy per slot, called one by one (lockstep then only interleaves the episodes).
    """

    def __init__(self, policy, n: int):
        self.batched = hasattr(policy, "start_batch")
        if self.batched:
            policy.start_batch(n)
            self.policy = policy
        else:
            self.copies = [policy] + [copy.deepcopy(policy) for _ in range(n - 1)]

    def reset(self, i: int, env, seed: int) -> None:
        if self.batched:
            self.policy.reset_slot(i)
        else:
            self.copies[i].reset(env, seed)

    def act(self, slots: list[int], obs: list[np.ndarray], envs: list) -> list[np.ndarray]:
        if self.batched:
            return list(self.policy.act_batch(slots, np.stack(obs), envs))
        return [self.copies[i].act(o, env) for i, o, env in zip(slots, obs, envs)]

    def observe(self, slots: list[int], rewards: list[float]) -> None:
        if self.batched:
            self.policy.observe_batch(slots, rewards)
        else:
            for i, r in zip(slots, rewards):
                self.copies[i].observe(r)


def lockstep_capacity(policy) -> int | None:
    """The most episodes `policy` may run side by side: None (any number), or 1 for a policy that draws from
    a process-global RNG (SB3 samples from torch's), whose episodes would steal each other's draws."""
    return 1 if getattr(policy, "uses_global_rng", False) else None


def run_lockstep(envs: list, policy, jobs: list[tuple[int, str | None]], record_actions: bool = False,
                 on_result=None) -> list[dict]:
    """Run the episodes `jobs` ((seed, video path or None), ...) on `envs` stepped in lockstep.

    A finished episode's env starts the next job at once. Returns one result per job, in job order:
    {"seed", "return", "length", "seconds"} (seconds: the episode's wall time, shared with its batch), plus
    "actions" (T, 3) float32 with `record_actions`. `on_result(result)` is called as each episode ends.
    """
    n = min(len(envs), len(jobs))
    slots = _Slots(policy, n)
    queue = list(enumerate(jobs))[::-1]  # popped from the end: job order
    results: list[dict | None] = [None] * len(jobs)
    job_of, obs, rewards, frames, started = [None] * n, [None] * n, [[] for _ in range(n)], [None] * n, [0.0] * n
    taken: list[list] = [[] for _ in range(n)]

    def start(i: int) -> bool:
        if not queue:
            job_of[i] = None
            return False
        k, (seed, video) = queue.pop()
        job_of[i], rewards[i], taken[i], started[i] = k, [], [], time.perf_counter()
        frames[i] = [] if video else None
        obs[i], _ = envs[i].reset(seed=seed)
        slots.reset(i, envs[i], seed)
        return True

    active = [i for i in range(n) if start(i)]
    while active:
        actions = slots.act(active, [obs[i] for i in active], [envs[i] for i in active])
        step_rewards, finished = [], []
        for i, action in zip(active, actions):
            if frames[i] is not None:
                frames[i].append(obs[i])
            obs[i], reward, terminated, truncated, _ = envs[i].step(action)
            rewards[i].append(reward)
            if record_actions:
                taken[i].append(action)
            step_rewards.append(float(reward))
            if terminated or truncated:
                finished.append(i)
        slots.observe(active, step_rewards)
        for i in finished:
            k = job_of[i]
            seed, video = jobs[k]
            if video:
                write_video(Path(video), np.stack(frames[i]))
            results[k] = {"seed": seed, "return": float(np.sum(np.asarray(rewards[i], dtype=np.float64))),
                          "length": len(rewards[i]), "seconds": time.perf_counter() - started[i]}
            if record_actions:
                results[k]["actions"] = np.stack(taken[i]).astype(np.float32)
            if on_result is not None:
                on_result(results[k])
            if not start(i):
                active.remove(i)
    return results  # type: ignore[return-value]


def write_video(path: Path, frames: np.ndarray) -> None:
    """Frames (T, 96, 96, 3) uint8 -> an H.264 mp4 any player opens (upscaled 4x for viewing)."""
    import av
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("h264", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = 384, 384, "yuv420p"
        for f in frames:
            big = cv2.resize(f, (384, 384), interpolation=cv2.INTER_NEAREST)
            for packet in stream.encode(av.VideoFrame.from_ndarray(big, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


__all__ = ["lockstep_capacity", "run_lockstep", "write_video"]
