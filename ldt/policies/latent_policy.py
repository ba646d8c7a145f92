"""dt / bc / bc-mlp checkpoints as behaviour policies: encode env frames online, keep a K-step context."""

from __future__ import annotations

import contextlib
import io
import math
import os
from pathlib import Path

import numpy as np
import torch

from ldt.core.errors import DataError
from ldt.data.contracts import ContractError, folder_hash
from ldt.hub.ids import is_repo_id
from ldt.policies.base import BehaviourPolicy, clip_action


def load_latent_model(path_or_id: str):
    """(model in eval mode, Resolved) for a dt/bc/bc-mlp checkpoint folder or Hub id."""
    from ldt.hub import resolve_checkpoint
    from ldt.models.registry import MODEL_TYPES, model_entry

    resolved = resolve_checkpoint(path_or_id)
    config_path = Path(resolved.root) / "config.json"
    if not config_path.exists():
        raise ContractError(f"{path_or_id}: no config.json; not an ldt checkpoint")
    from ldt.core.checked_reads import check_safetensors, read_json
    from ldt.core.config_types import check_config_types

    config = read_json(config_path)  # a corrupt or hand-edited file: one line naming it
    target = config.get("target_return")
    if isinstance(target, float) and not math.isfinite(target):
        raise ContractError(f"{config_path}: target_return is {target}; it must be a finite number")
    model_type = config.get("model_type")
    if model_type not in MODEL_TYPES:
        raise ContractError(f"{path_or_id}: config.json model_type {model_type!r} is not one of "
                            f"{tuple(MODEL_TYPES)}")
    model_cls, config_cls, _ = model_entry(model_type)
    try:  # `"context": "abc"`: one line, not a TypeError; it names the model type the fields were read as
        check_config_types(config, config_cls, config_path)
    except DataError as err:
        raise DataError(f"{err} (read as model_type {model_type!r}, which config.json names)") from None
    # strict: a checkpoint missing a weight (e.g. the state statistics) must not load silently;
    # the mixin prints "Loading weights from local directory" on every load, which evaluation
    # workers would repeat per episode
    check_safetensors(Path(resolved.root) / "model.safetensors")
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            model = model_cls.from_pretrained(str(resolved.root), strict=True)
    except (RuntimeError, ValueError, TypeError, KeyError) as err:  # torch: "size mismatch for ...", missing keys
        if "size mismatch" not in str(err) and "Missing key" not in str(err) and "Unexpected key" not in str(err):
            raise
        first = next((line.strip() for line in str(err).splitlines() if "size mismatch" in line or "key" in line),
                     str(err).splitlines()[0])
        raise ContractError(f"{config_path}: its settings (model_type {model_type!r}, context "
                            f"{config.get('context')!r}, ...) do not fit model.safetensors: {first}") from None
    model.eval()
    return model, resolved


def _recorded_encoder(recorded: dict, checkpoint: Path | None) -> str:
    """Where the recorded encoder is now. A Hub id is itself; a local folder (recorded by its absolute path) that
    has moved is looked for beside the checkpoint, as when a project folder was copied whole (the content hash
    is checked on load either way, so a wrong guess is refused, never used)."""
    source = recorded.get("repo_id")
    # local: flagged so, or no revision (the Hub always gives a commit), or no Hub id at all
    local = recorded.get("local") is True or not recorded.get("revision") or not is_repo_id(source)
    if not local or Path(source).exists():
        return source
    name = Path(source).name
    for base in ([checkpoint.parent, checkpoint.parent.parent] if checkpoint is not None else []):
        if (base / name / "config.json").is_file():
            return str(base / name)
    raise ContractError(f"the checkpoint's recorded encoder, local folder {source}, is not there (nor {name}/ beside "
                        f"the checkpoint); pass --encoder PATH_OR_ID (its content hash must be "
                        f"{str(recorded.get('hash'))[:12]}…)")


def _load_encoder(config, explicit: str | None, checkpoint: Path | None = None, device: str = "cpu"):
    """The VAE the checkpoint was trained on, verified by content hash; a different explicit one is refused."""
    from ldt.models.encoders import load_encoder
    from ldt.env.factory import ObsTransform

    recorded = config.encoder or {}
    if not recorded.get("hash"):
        raise ContractError("checkpoint config.json records no encoder hash; cannot verify its encoder")
    if explicit is None and not recorded.get("repo_id"):
        raise ContractError("checkpoint config.json records no encoder repo_id; pass --encoder PATH_OR_ID")
    source = explicit if explicit is not None else _recorded_encoder(recorded, checkpoint)

    def verify(got: str) -> None:  # before any weights load: the wrong encoder is never read
        if got != recorded["hash"]:
            who = "the encoder passed" if explicit is not None else f"encoder {source!r}"
            raise ContractError(f"{who} has hash {got[:12]}…, but this policy was trained on latents of "
                                f"encoder {recorded.get('repo_id')!r} with hash {recorded['hash'][:12]}…; "
                                "refusing to mix them")

    vae, resolved, _ = load_encoder(source, device=device, verify=verify)
    if config.transform and ObsTransform.from_dict(config.transform) != vae.transform:
        raise ContractError(f"encoder transform {vae.transform.to_dict()} differs from the checkpoint's "
                            f"{config.transform}")
    return vae, resolved


class LatentPolicy(BehaviourPolicy):
    """Drives with a latent model: frame -> encoder posterior mean -> last K steps -> action of the last step.

    A DT is conditioned on `target_return`, decreased by each reward the env gives (`observe`); a model that
    predicts its own conditioning (`act_with_return`, e.g. Reinformer) writes its prediction into the context.

    The context holds B independent episodes ("slots") so `ldt.cli.eval` can step B envs in lockstep with one
    encoder call and one model call per step (`start_batch`, `reset_slot`, `act_batch`, `observe_batch`); the
    per-episode BehaviourPolicy interface (`reset` / `act` / `observe`) is slot 0 of a batch of one. Slots never
    mix: a slot's action depends on the rest of the batch only through the kernels' rounding, which in bf16
    (oneDNN's AMX kernels accumulate in a fixed order) is none at all on this CPU (bit-identical, tested); in
    float32 the encoder is made batch-size independent (`pad_lone_frame`), but MKL picks its GEMM kernel by
    matrix size, so a small model's rows can still differ in the last bit.
    """

    stochastic = False

    def __init__(self, model, encoder, spec: str, checkpoint_hash: str, target_return: float | None = None,
                 precision: str = "auto"):
        from ldt.core.precision import resolve_precision

        self.model, self.encoder, self.spec = model, encoder, spec
        self.config = model.config
        self.checkpoint_hash = checkpoint_hash
        self.target_return = float(getattr(self.config, "target_return", 0.0) if target_return is None
                                   else target_return)
        # steps kept per episode: the model's window (a registered model type without one keeps `context`)
        self.context = int(getattr(self.config, "window_length", None) or self.config.context)
        self.device = next(model.parameters()).device
        self.precision = resolve_precision(precision, self.device)
        # oneDNN runs a float32 convolution over a batch of exactly one frame with another kernel than over two
        # or more (latents differ by ~1e-6, enough to fork a rollout within 200 steps), so a lone fp32 frame is
        # encoded in a batch of two: then every batch size gives the same rows. bf16 needs no such help (its
        # kernels gave identical rows at every batch size). LDT_UNPADDED_FP32=1 turns this off: the plain
        # batch-of-one computation `ldt eval` did before batching (scripts/bench_eval.py's baseline).
        self.pad_lone_frame = self.precision == "fp32" and os.environ.get("LDT_UNPADDED_FP32") != "1"
        self.reset(None, 0)

    def describe(self) -> dict:
        return {"spec": self.spec, "type": type(self).__name__, "model_type": self.config.model_type,
                "checkpoint": {"repo_id": self.spec, "hash": self.checkpoint_hash},
                "encoder": dict(getattr(self.config, "encoder", {}) or {}), "target_return": self.target_return,
                "context": self.context}

    # ---- B episodes side by side (ldt.cli.eval's lockstep loop) -----------------------------------
    def start_batch(self, n: int) -> None:
        """Room for n episodes; every slot starts empty (call `reset_slot` before a slot's first step)."""
        k, d = self.context, int(self.config.state_dim)
        # left-padded contexts, oldest first: the same layout as ldt.data.windows' training windows
        self.states = np.zeros((n, k, d), np.float32)
        self.actions = np.zeros((n, k, 3), np.float32)
        self.rtg = np.zeros((n, k, 1), np.float32)
        self.timesteps = np.zeros((n, k), np.int64)
        self.mask = np.zeros((n, k), bool)
        self.steps = np.zeros(n, np.int64)                        # t of each slot's next step
        self.returns_to_go = np.full(n, self.target_return, np.float64)  # running conditioning per slot

    def reset_slot(self, i: int) -> None:
        """Start a new episode in slot i."""
        for arr in (self.states, self.actions, self.rtg, self.timesteps, self.mask):
            arr[i] = 0
        self.steps[i] = 0
        self.returns_to_go[i] = self.target_return

    def prime_batch(self, slots, states: np.ndarray, actions: np.ndarray, earned: np.ndarray,
                    timesteps: np.ndarray, mask: np.ndarray, now: np.ndarray, earned_now: np.ndarray) -> None:
        """Fill slots' contexts with steps already played elsewhere (a dream's real prefix): states (B, K, D),
        actions (B, K, 3), what each episode had earned before each step (B, K), timesteps (B, K) and mask (B, K),
        the newest last; `now` (B,) is the timestep of each slot's next step and `earned_now` (B,) the return
        before it (a DT's running target is the target minus that). The next act_batch then sees the
        same window a real episode would have at that step, not an episode's empty start."""
        slots = np.asarray(slots, dtype=np.int64)
        k = self.context
        self.states[slots] = states[:, -k:]
        self.actions[slots] = actions[:, -k:]
        self.rtg[slots, :, 0] = (self.target_return - earned[:, -k:]) * mask[:, -k:]
        self.timesteps[slots] = timesteps[:, -k:] * mask[:, -k:]
        self.mask[slots] = mask[:, -k:]
        self.steps[slots] = now
        self.returns_to_go[slots] = self.target_return - np.asarray(earned_now, np.float64)

    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Raw frames (B, 96, 96, 3) uint8 -> latents (B, D) float32, under the policy's precision."""
        from ldt.core.precision import autocast

        frames = np.asarray(frames, dtype=np.uint8)
        lone = self.pad_lone_frame and len(frames) == 1
        with autocast(self.precision, self.device):
            z = self.encoder.encode_frames(np.concatenate([frames, frames]) if lone else frames)
        return np.asarray(z[:len(frames)], dtype=np.float32)                                  # (B, D)

    def act_batch(self, slots, frames: np.ndarray | None, envs=None, latents: np.ndarray | None = None) -> np.ndarray:
        """Actions (B, 3) float32 for the episodes in `slots` (B slot indices), given their current frames, or
        their latents (B, D) where no frame exists (a dream: ldt.evaluation.dream).

        A checkpoint trained with `use_state` also reads each episode's env (`envs`, B of them): the car's
        telemetry (`ldt.env.factory.car_telemetry`) is appended to its latent, as the training windows did.
        """
        from ldt.core.precision import autocast

        slots = np.asarray(slots, dtype=np.int64)
        states = self.encode(frames) if latents is None else np.asarray(latents, np.float32)  # (B, D)
        if getattr(self.config, "use_state", False):
            from ldt.env.factory import car_telemetry

            if envs is None or len(envs) != len(slots):
                raise ContractError("this policy was trained with use_state (observation.state): act_batch needs "
                                    "the env of every slot to read the car's telemetry")
            states = np.concatenate([states, np.stack([car_telemetry(e) for e in envs])], axis=1)  # (B, D + 7)
        # slide each window one step left and append "now"
        for arr in (self.states, self.actions, self.rtg, self.timesteps, self.mask):
            arr[slots, :-1] = arr[slots, 1:]
        self.states[slots, -1] = states
        self.actions[slots, -1] = 0.0  # the action at "now" is what is being predicted; its token is unseen
        self.rtg[slots, -1, 0] = self.returns_to_go[slots]
        self.timesteps[slots, -1] = self.steps[slots]
        self.mask[slots, -1] = True
        batch = {key: torch.from_numpy(arr[slots]).to(self.device) for key, arr in
                 (("states", self.states), ("actions", self.actions), ("returns_to_go", self.rtg),
                  ("timesteps", self.timesteps), ("mask", self.mask))}                      # (B, K, ...)
        with torch.no_grad(), autocast(self.precision, self.device):
            if hasattr(self.model, "act_with_return"):  # the model decides what the step is conditioned on
                out, used = self.model.act_with_return(batch)
                self.rtg[slots, -1, 0] = used.float().cpu().numpy()
            else:
                out = self.model.act(batch)
        actions = clip_action(out.float().cpu().numpy()).reshape(-1, 3)                     # (B, 3)
        self.actions[slots, -1] = actions
        self.steps[slots] += 1
        return actions

    def observe_batch(self, slots, rewards) -> None:
        # the paper's conditioning: each target shrinks by what its episode has earned
        self.returns_to_go[np.asarray(slots, dtype=np.int64)] -= np.asarray(rewards, dtype=np.float64)

    # ---- one episode (BehaviourPolicy) -------------------------------------------------------------
    def reset(self, env, seed: int) -> None:
        super().reset(env, seed)
        self.start_batch(1)

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        return self.act_batch([0], np.asarray(obs)[None], None if env is None else [env])[0]

    def observe(self, reward: float) -> None:
        self.observe_batch([0], [float(reward)])

    @property
    def t(self) -> int:
        return int(self.steps[0])

    @property
    def return_to_go(self) -> float:
        """Slot 0's running return-to-go (the one-episode interface's)."""
        return float(self.returns_to_go[0])


def load_latent_policy(path_or_id: str, encoder: str | None = None, target_return: float | None = None,
                       precision: str = "auto", device: str | None = None) -> LatentPolicy:
    """A latent-policy checkpoint (any `ldt.models.registry` type) as a BehaviourPolicy, with the encoder its config
    records (or `encoder`, which must have the recorded content hash); `precision` as `--precision`; both models
    on `device` (default: cuda where available, else cpu)."""
    from ldt.data.contracts import TELEMETRY_NAMES

    model, resolved = load_latent_model(path_or_id)
    from ldt.core.devices import default_device

    device = default_device(device)  # cuda where torch sees one: eval's workers are spawned, each loads its own
    model = model.to(device)
    vae, _ = _load_encoder(model.config, encoder, Path(resolved.root) if resolved.local else None, device)
    extra = len(TELEMETRY_NAMES) if getattr(model.config, "use_state", False) else 0  # observation.state
    if int(vae.latent_dim) + extra != int(model.config.state_dim):
        raise ContractError(f"encoder latent dim {vae.latent_dim}{f' + {extra} telemetry' if extra else ''} != "
                            f"the policy's state dim {model.config.state_dim}")
    return LatentPolicy(model, vae, spec=str(path_or_id), checkpoint_hash=folder_hash(resolved.root),
                        target_return=target_return, precision=precision)


__all__ = ["LatentPolicy", "load_latent_policy", "load_latent_model"]
