"""Test helper: a small raw LeRobotDataset of real CarRacing frames, written through lerobot itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.data.contracts import (COLLECT_FEATURES, COMMON_FEATURES, RAW_FEATURES, RAW_IMAGE_KEY, STATE_FEATURES, STATE_KEY,
                           TASK, base_meta, return_to_go, write_ldt_meta)

POLICIES = [{"index": 0, "spec": "random"}, {"index": 1, "spec": "pursuit:skill=1"}]


def write_raw_dataset(root: Path, episodes: int = 3, steps: int = 30, seed: int = 0, image: bool = True,
                      state: bool = True) -> Path:
    """`episodes` episodes of `steps` env steps (seeds seed, seed+1, ...), a gently steering gas policy.

    image=False writes the same columns without `observation.image` (a dataset the VAE stages must refuse);
    state=False leaves out `observation.state`, as datasets written before it existed do.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.env.factory import car_telemetry, make_env

    features = {**(RAW_FEATURES if image else COMMON_FEATURES), **(STATE_FEATURES if state else {})}
    assert not (image and state) or features == COLLECT_FEATURES
    ds = LeRobotDataset.create("local/raw", fps=50, features=features, root=root, use_videos=image)
    env = make_env(max_episode_steps=steps)
    rng = np.random.default_rng(seed)
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        rows = []
        for t in range(steps):
            action = np.array([rng.uniform(-0.3, 0.3), 0.6, 0.0], np.float32)
            telemetry = car_telemetry(env)
            nxt, reward, terminated, truncated, _ = env.step(action)
            rows.append((obs, action, reward, terminated or truncated or t == steps - 1, truncated, telemetry))
            obs = nxt
            if terminated or truncated:
                break
        rtg = return_to_go(np.array([r[2] for r in rows]))
        for (frame, action, reward, done, truncated, telemetry), g in zip(rows, rtg):
            item = {"action": action, "next.reward": np.array([reward], np.float32),
                    "next.done": np.array([done]), "next.truncated": np.array([truncated]),
                    "return_to_go": np.array([g], np.float32), "seed": np.array([seed + ep]),
                    "policy_index": np.array([ep % 2]), "task": TASK}
            if image:
                item[RAW_IMAGE_KEY] = frame
            if state:
                item[STATE_KEY] = telemetry
            ds.add_frame(item)
        ds.save_episode()
    ds.finalize()
    env.close()
    write_ldt_meta(root, {**base_meta("raw", renderer="exact"), "policies": POLICIES,
                          "seeds": list(range(seed, seed + episodes))})
    return Path(root)
