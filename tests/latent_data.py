"""Test helper: small latent LeRobotDatasets with hand-known contents, written through lerobot itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.data.contracts import TASK, base_meta, latent_features, return_to_go, write_ldt_meta


def target_actions(states: np.ndarray) -> np.ndarray:
    """A smooth function of the latent that a policy can learn: (N, D) -> (N, 3) in CarRacing's box."""
    steer = 0.8 * np.tanh(states[:, 0] + 0.5 * states[:, 1])
    gas = 0.5 + 0.4 * np.tanh(states[:, 2])
    brake = 0.3 * (states[:, 3] > 0.5)
    return np.stack([steer, gas, brake], axis=1).astype(np.float32)


def pinned_latent(base: Path, lengths: list[int]) -> Path:
    """An untrained tiny VAE saved in `base/vae` and a latent dataset of its width pinned to it by hash, so that
    `ldt eval` of a policy trained on it can encode env frames online."""
    import torch

    from ldt.data.contracts import folder_hash
    from ldt.models.vae import VAEGAN, preset_config

    torch.manual_seed(0)
    vae = VAEGAN(preset_config("tiny"))
    vae.save_pretrained(base / "vae")
    encoder = {"repo_id": str(base / "vae"), "hash": folder_hash(base / "vae")}
    return write_latent_dataset(base / "lat", lengths, dim=vae.latent_dim, encoder=encoder)


def write_latent_dataset(root: Path, lengths: list[int], dim: int = 8, seed: int = 0, policies=None,
                         encoder: dict | None = None, hand_made: bool = False, state: bool = False,
                         lag: int = 0) -> Path:
    """A latent dataset with one episode per entry of `lengths`.

    hand_made: latents are `100 * episode + t` in every dimension, actions `[t / 1000, 0.5, 0]`,
    rewards `episode + t` and a `return_to_go` column of `50 + 100 * episode - t` (deliberately not
    the rewards' sum, so a loader that recomputes it is caught), so windows can be checked by hand.
    Otherwise random latents with `target_actions(states)`. `policies[e]` is episode e's policy
    index (default e % 2). state: also an `observation.state` column (7 random telemetry floats per frame).
    lag: the actions are `target_actions` of the latent `lag` steps earlier (of zeros before the episode's start),
    so only a policy that sees the history can predict them.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    ds = LeRobotDataset.create("local/latent-test", fps=50, features=latent_features(dim, state=state), root=root,
                               use_videos=False)
    for e, length in enumerate(lengths):
        if hand_made:
            states = np.repeat((100.0 * e + np.arange(length, dtype=np.float32))[:, None], dim, axis=1)
            actions = np.stack([np.arange(length) / 1000.0, np.full(length, 0.5), np.zeros(length)], 1)
            rewards = (e + np.arange(length)).astype(np.float32)
        else:
            states = rng.normal(size=(length, dim)).astype(np.float32)
            past = np.concatenate([np.zeros((lag, dim), np.float32), states])[:length]
            actions = target_actions(past)
            rewards = rng.normal(size=length).astype(np.float32)
        rtg = (50.0 + 100 * e - np.arange(length)).astype(np.float32) if hand_made else return_to_go(rewards)
        pol = e % 2 if policies is None else policies[e]
        telemetry = rng.normal(size=(length, 7)).astype(np.float32) if state else None
        for t in range(length):
            ds.add_frame({
                **({"observation.state": telemetry[t]} if state else {}),
                "observation.latent": states[t].astype(np.float32),
                "action": actions[t].astype(np.float32),
                "next.reward": rewards[t:t + 1],
                "next.done": np.array([t == length - 1]),
                "next.truncated": np.array([False]),
                "return_to_go": rtg[t:t + 1],
                "seed": np.array([1000 + e], dtype=np.int64),
                "policy_index": np.array([pol], dtype=np.int64),
                "task": TASK,
            })
        ds.save_episode()
    ds.finalize()
    n_pol = 1 + max(e % 2 if policies is None else policies[e] for e in range(len(lengths)))
    write_ldt_meta(root, {
        **base_meta("latent"), "latent_dim": dim,
        "transform": {"name": "resize_gray", "size": 64, "grayscale": True},
        "source": {"repo_id": "local/raw-test", "revision": None, "content_hash": "0" * 64},
        "encoder": encoder or {"repo_id": "local/vae-test", "hash": "f" * 64},
        "policies": [{"index": i, "spec": "random"} for i in range(n_pol)],
    })
    return Path(root)
