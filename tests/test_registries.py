"""Issue 12: a new encoder and a new offline model type are one module plus one registry line each.

This file is that module: a tiny pooling encoder and a linear latent policy, registered with
`ldt.models.encoders.register_encoder` and `ldt.models.registry.register_model`, then driven through the real verbs
`ldt encode` -> `ldt train` -> `ldt eval` with no other edit. Also: the policy-scheme table checks and
builds a spec through one entry.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import torch.nn as nn
from huggingface_hub import PyTorchModelHubMixin
from raw_data import write_raw_dataset

from ldt.cli.main import main
from ldt.data.contracts import LATENT_KEY, folder_hash, read_columns, read_ldt_meta
from ldt.models.dt import DTConfig
from ldt.models.dt.modeling_dt import LatentPolicyModel
from ldt.models.encoders import LatentEncoder, load_encoder, register_encoder, unregister_encoder
from ldt.env.factory import ObsTransform
from ldt.data.frames import EpisodeFrames
from ldt.models.registry import MODEL_TYPES, model_entry, register_model, unregister_model

POOL = 8  # the pooling encoder averages 8x8 blocks of the 64x64 gray frame: D = 64


class PoolEncoder(nn.Module, PyTorchModelHubMixin, library_name="ldt"):
    """A stand-in second encoder: block-mean pooling of the 64x64 gray frame, times a stored scale."""

    def __init__(self, model_type: str = "pool-test", scale: float = 2.0):
        super().__init__()
        self.model_type = model_type
        self.transform = ObsTransform()
        side = self.transform.size // POOL
        self.latent_shape = (1, side, side)
        self.latent_dim = side * side
        self.scale = nn.Parameter(torch.tensor(float(scale)))  # so the checkpoint has weights to pin

    def encode_frames(self, frames: np.ndarray, batch_size: int = 256) -> np.ndarray:
        x = self.transform(np.asarray(frames, np.uint8)).astype(np.float32)[..., 0] / 255.0   # (N, 64, 64)
        n, side = len(x), self.transform.size // POOL
        pooled = x.reshape(n, side, POOL, side, POOL).mean(axis=(2, 4))                        # (N, 8, 8)
        return (pooled.reshape(n, -1) * float(self.scale.detach())).astype(np.float32)         # (N, 64)

    def decode_latents(self, latents: np.ndarray) -> np.ndarray:
        side = self.transform.size // POOL
        z = np.asarray(latents, np.float32).reshape(-1, side, side) / float(self.scale.detach())
        up = np.repeat(np.repeat(z, POOL, axis=1), POOL, axis=2)                               # (N, 64, 64)
        return np.clip(up * 255.0, 0, 255).astype(np.uint8)[..., None]


@dataclass
class LinearConfig(DTConfig):
    """DT's knobs (the trainer reads steps, lr, context, ...); the model uses only state_dim and act_dim."""

    model_type: str = "linear-test"


class LinearPolicy(LatentPolicyModel, PyTorchModelHubMixin, library_name="ldt"):
    """A stand-in offline method: one linear layer from the normalised current state to the action head."""

    def __init__(self, config: LinearConfig):
        super().__init__()
        if isinstance(config, dict):
            config = LinearConfig(**{k: v for k, v in config.items() if k in LinearConfig.__dataclass_fields__})
        self.config = config
        self._init_common(config.state_dim, config.hidden_size, config.act_dim, config.action_mode)
        self.proj = nn.Linear(config.state_dim, config.hidden_size)

    def forward(self, batch: dict) -> torch.Tensor:
        return self.head(self.proj(self.normalized_states(batch["states"])))   # (B, K, D) -> (B, K, A)


@pytest.fixture
def registered():
    """The one line each: a registry entry (removed afterwards, so other tests see the stock registries)."""
    register_encoder("pool-test", lambda root, device: PoolEncoder.from_pretrained(str(root)).to(device).eval())
    register_model("linear-test", LinearPolicy, LinearConfig, {"tiny": {"steps": 4, "batch_size": 8, "context": 4,
                                                                       "hidden_size": 16, "n_layer": 1}})
    yield
    unregister_encoder("pool-test")
    unregister_model("linear-test")


def test_vaegan_satisfies_the_encoder_protocol(tmp_path):
    from ldt.models.vae import VAEGAN, preset_config

    VAEGAN(preset_config("tiny")).save_pretrained(tmp_path / "vae")
    model, resolved, content_hash = load_encoder(str(tmp_path / "vae"), device="cpu")
    assert isinstance(model, LatentEncoder) and content_hash == folder_hash(tmp_path / "vae")
    frames = np.random.default_rng(0).integers(0, 256, size=(3, 96, 96, 3), dtype=np.uint8)
    assert model.encode_frames(frames).shape == (3, model.latent_dim)
    assert set(MODEL_TYPES) >= {"dt", "bc", "bc-mlp"} and model_entry("dt")[1] is DTConfig


def test_unknown_types_name_the_registered_ones(tmp_path):
    from ldt.core.errors import ContractError

    with pytest.raises(ContractError, match="unknown model type 'nope'.*dt"):
        model_entry("nope")
    PoolEncoder().save_pretrained(tmp_path / "enc")  # config.json says pool-test, which is not registered
    with pytest.raises(ContractError, match="model_type is 'pool-test', expected 'vaegan'"):
        load_encoder(str(tmp_path / "enc"))
    with pytest.raises(ValueError, match="already registered"):
        register_model("dt", LinearPolicy, LinearConfig, {})


def test_new_encoder_and_model_type_run_encode_train_eval(registered, tmp_path, capsys):
    raw = write_raw_dataset(tmp_path / "raw", episodes=2, steps=20, seed=3)
    enc = tmp_path / "enc"
    PoolEncoder(scale=2.0).save_pretrained(enc)

    assert main(["encode", "--dataset", str(raw), "--vae", str(enc), "--out", str(tmp_path / "latent")]) == 0
    meta = read_ldt_meta(tmp_path / "latent")
    assert meta["latent_dim"] == 64 and meta["encoder"]["hash"] == folder_hash(enc)
    latents = read_columns(tmp_path / "latent", [LATENT_KEY])[LATENT_KEY]
    assert latents.shape == (40, 64)
    first = PoolEncoder.from_pretrained(str(enc)).encode_frames(EpisodeFrames(raw).episode(0))
    np.testing.assert_allclose(latents[:20], first, rtol=0, atol=1e-6)  # the registered encoder made them

    ckpt = tmp_path / "linear"
    assert "linear-test" in MODEL_TYPES
    assert main(["train", "linear-test", "--dataset", str(tmp_path / "latent"), "--out", str(ckpt),
                 "--preset", "tiny"]) == 0
    config = json.loads((ckpt / "config.json").read_text())
    assert config["model_type"] == "linear-test" and config["state_dim"] == 64 and config["steps"] == 4

    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", str(ckpt), "--episodes", "1", "--max-steps", "5", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["episodes"] == 1 and res["lengths"] == [5] and np.isfinite(res["mean"])
    # what eval drove is the registered pair, dispatched from config.json: the linear model on the pooling encoder
    import ldt

    policy = ldt.load_policy(str(ckpt))
    assert isinstance(policy.behaviour.model, LinearPolicy) and isinstance(policy.behaviour.encoder, PoolEncoder)
    frame = np.random.default_rng(0).integers(0, 256, (96, 96, 3), dtype=np.uint8)
    action = policy.select_action(frame)
    assert action.shape == (3,) and np.all(np.isfinite(action))


def test_one_scheme_entry_checks_and_builds_a_spec():
    from ldt.policies import SCHEMES, PolicySpecError, make_policy, register_scheme, validate_spec
    from ldt.policies.random_policy import RandomPolicy

    for bad in ("ppo:", "pursuit:skill=2", "random:x", "nope"):
        with pytest.raises(PolicySpecError):
            validate_spec(bad)
        with pytest.raises(PolicySpecError):
            make_policy(bad)
    assert make_policy("pursuit:skill=0.25").skill == 0.25

    def validate(rest: str, spec: str) -> None:
        if rest not in ("", "calm"):
            raise PolicySpecError(f"bad mood in {spec!r}")

    register_scheme("mood-test", validate, lambda rest, spec, **_: RandomPolicy())
    try:
        validate_spec("mood-test:calm")
        assert isinstance(make_policy("mood-test:calm"), RandomPolicy)
        with pytest.raises(PolicySpecError, match="bad mood"):
            make_policy("mood-test:angry")  # the factory is never reached past a failing check
    finally:
        SCHEMES.pop("mood-test")
