"""dt / bc / bc-mlp checkpoints as behaviour policies: encode env frames online, keep a K-step context."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import torch

from ldt.contracts import ContractError, folder_hash
from ldt.policies.base import BehaviourPolicy, clip_action


def load_latent_model(path_or_id: str):
    """(model in eval mode, Resolved) for a dt/bc/bc-mlp checkpoint folder or Hub id."""
    from ldt.hub import resolve_checkpoint
    from ldt.train_offline import MODEL_TYPES, model_classes

    resolved = resolve_checkpoint(path_or_id)
    config_path = Path(resolved.root) / "config.json"
    if not config_path.exists():
        raise ContractError(f"{path_or_id}: no config.json; not an ldt checkpoint")
    config = json.loads(config_path.read_text())
    model_type = config.get("model_type")
    if model_type not in MODEL_TYPES:
        raise ContractError(f"{path_or_id}: config.json model_type {model_type!r} is not one of {MODEL_TYPES}")
    model_cls, _, _ = model_classes(model_type)
    # strict: a checkpoint missing a weight (e.g. the state statistics) must not load silently;
    # the mixin prints "Loading weights from local directory" on every load, which evaluation
    # workers would repeat per episode
    with contextlib.redirect_stdout(io.StringIO()):
        model = model_cls.from_pretrained(str(resolved.root), strict=True)
    model.eval()
    return model, resolved


def _load_encoder(config, explicit: str | None):
    """The VAE the checkpoint was trained on, verified by content hash; a different explicit one is refused."""
    from ldt.env import ObsTransform
    from ldt.hub import resolve_checkpoint

    recorded = config.encoder or {}
    if not recorded.get("hash"):
        raise ContractError("checkpoint config.json records no encoder hash; cannot verify its encoder")
    source = explicit if explicit is not None else recorded.get("repo_id")
    if not source:
        raise ContractError("checkpoint config.json records no encoder repo_id; pass encoder=PATH_OR_ID")
    resolved = resolve_checkpoint(source)
    got = folder_hash(resolved.root)
    if got != recorded["hash"]:
        who = "the encoder passed" if explicit is not None else f"encoder {source!r}"
        raise ContractError(f"{who} has hash {got[:12]}…, but this policy was trained on latents of encoder "
                            f"{recorded.get('repo_id')!r} with hash {recorded['hash'][:12]}…; refusing to mix them")
    from ldt.vae import VAEGAN  # only once the hash says it is the right one

    with contextlib.redirect_stdout(io.StringIO()):
        vae = VAEGAN.from_pretrained(str(resolved.root))
    vae.eval()
    if config.transform and ObsTransform.from_dict(config.transform) != vae.transform:
        raise ContractError(f"encoder transform {vae.transform.to_dict()} differs from the checkpoint's "
                            f"{config.transform}")
    return vae, resolved


class LatentPolicy(BehaviourPolicy):
    """Drives with a latent model: frame -> VAE posterior mean -> last K steps -> action of the last step.

    A DT is conditioned on `target_return`, decreased by each reward the env gives (`observe`).
    """

    stochastic = False

    def __init__(self, model, encoder, spec: str, checkpoint_hash: str, target_return: float | None = None):
        self.model, self.encoder, self.spec = model, encoder, spec
        self.config = model.config
        self.checkpoint_hash = checkpoint_hash
        self.target_return = float(self.config.target_return if target_return is None else target_return)
        self.context = int(self.config.context)
        self.device = next(model.parameters()).device
        self.reset(None, 0)

    def describe(self) -> dict:
        return {"spec": self.spec, "type": type(self).__name__, "model_type": self.config.model_type,
                "checkpoint": {"repo_id": self.spec, "hash": self.checkpoint_hash},
                "encoder": dict(self.config.encoder), "target_return": self.target_return,
                "context": self.context}

    def reset(self, env, seed: int) -> None:
        super().reset(env, seed)
        k, d = self.context, int(self.config.state_dim)
        # left-padded context, oldest first: the same layout as ldt.windows' training windows
        self.states = np.zeros((1, k, d), np.float32)
        self.actions = np.zeros((1, k, 3), np.float32)
        self.rtg = np.zeros((1, k, 1), np.float32)
        self.timesteps = np.zeros((1, k), np.int64)
        self.mask = np.zeros((1, k), bool)
        self.t = 0
        self.return_to_go = self.target_return

    def _push(self, state: np.ndarray) -> None:
        for arr in (self.states, self.actions, self.rtg, self.timesteps, self.mask):
            arr[:, :-1] = arr[:, 1:].copy()
        self.states[0, -1] = state
        self.actions[0, -1] = 0.0  # the action at "now" is what is being predicted; its token is unseen
        self.rtg[0, -1, 0] = self.return_to_go
        self.timesteps[0, -1] = self.t
        self.mask[0, -1] = True

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        state = self.encoder.encode_frames(np.asarray(obs, dtype=np.uint8)[None])[0]        # (D,)
        self._push(state)
        batch = {k: torch.from_numpy(v).to(self.device) for k, v in
                 (("states", self.states), ("actions", self.actions), ("returns_to_go", self.rtg),
                  ("timesteps", self.timesteps), ("mask", self.mask))}
        action = clip_action(self.model.act(batch)[0].float().cpu().numpy())
        self.actions[0, -1] = action
        self.t += 1
        return action

    def observe(self, reward: float) -> None:
        # the paper's conditioning: the target shrinks by what has been earned
        self.return_to_go -= float(reward)


def load_latent_policy(path_or_id: str, encoder: str | None = None,
                       target_return: float | None = None) -> LatentPolicy:
    """A dt/bc/bc-mlp checkpoint as a BehaviourPolicy, with the encoder recorded in its config."""
    model, resolved = load_latent_model(path_or_id)
    vae, _ = _load_encoder(model.config, encoder)
    if int(vae.latent_dim) != int(model.config.state_dim):
        raise ContractError(f"encoder latent dim {vae.latent_dim} != the policy's state dim {model.config.state_dim}")
    return LatentPolicy(model, vae, spec=str(path_or_id), checkpoint_hash=folder_hash(resolved.root),
                        target_return=target_return)


__all__ = ["LatentPolicy", "load_latent_policy", "load_latent_model"]
