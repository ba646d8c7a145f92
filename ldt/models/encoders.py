"""Latent encoders (VAE-GAN, ...): the `LatentEncoder` protocol and `load_encoder(ID_OR_DIR)` by model_type.

`ldt encode` and the latent policies of `ldt eval` load their encoder here, never a model class directly, so a
new encoder (e.g. a VQ-VAE) is one module implementing `LatentEncoder` plus one `register_encoder` line.
An encoder checkpoint is a folder (or Hub model repo) with a `config.json` naming its `model_type`; it is
pinned everywhere by its content hash (`ldt.data.contracts.folder_hash`).
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ldt.core.errors import ContractError
from ldt.core.checked_reads import check_safetensors, read_json
from ldt.core.config_types import check_config_types
from ldt.data.contracts import folder_hash
from ldt.hub import resolve_checkpoint


@runtime_checkable
class LatentEncoder(Protocol):
    """What every stage needs of an encoder.

    `transform` is the `ldt.env.factory.ObsTransform` the encoder applies to raw (96, 96, 3) uint8 frames itself;
    `latent_shape` is the unflattened latent (e.g. (C, H, W)), `latent_dim` its product D.
    """

    transform: Any
    latent_dim: int
    latent_shape: tuple[int, ...]

    def encode_frames(self, frames: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Raw env frames (N, 96, 96, 3) uint8 -> latents (N, D) float32 (deterministic: the posterior mean)."""

    def decode_latents(self, latents: np.ndarray) -> np.ndarray:
        """Latents (N, D) -> frames in the encoder's transformed space, uint8."""


# model_type -> loader(folder, device) -> a LatentEncoder in eval mode on `device`
_ENCODERS: dict[str, Callable[[Path, str], LatentEncoder]] = {}


def register_encoder(model_type: str, loader: Callable[[Path, str], LatentEncoder], replace: bool = False) -> None:
    """Register how to load an encoder checkpoint whose config.json says `model_type`."""
    if model_type in _ENCODERS and not replace:
        raise ValueError(f"encoder type {model_type!r} is already registered")
    _ENCODERS[model_type] = loader


def unregister_encoder(model_type: str) -> None:
    _ENCODERS.pop(model_type, None)


def encoder_types() -> tuple[str, ...]:
    return tuple(_ENCODERS)


def encoder_model_type(root: Path, what: str) -> str:
    """The registered model_type in `root/config.json`; a ContractError naming the file otherwise."""
    cfg_path = Path(root) / "config.json"
    if not cfg_path.is_file():
        raise ContractError(f"encoder checkpoint {what}: no config.json")
    try:
        model_type = json.loads(cfg_path.read_text()).get("model_type")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as err:
        raise ContractError(f"encoder checkpoint {what}: {cfg_path} is not a JSON object ({err})") from None
    if model_type not in _ENCODERS:
        raise ContractError(f"encoder checkpoint {what}: model_type is {model_type!r}, expected "
                            f"{' or '.join(map(repr, _ENCODERS))}")
    return model_type


def load_encoder(id_or_dir: str, device: str | None = None, verify: Callable[[str], None] | None = None):
    """Resolve and load an encoder checkpoint; returns (encoder, Resolved, folder hash).

    `verify(hash)` is called before any weights are read, so a caller pinning a hash refuses the wrong
    encoder without loading it. `device` None means cuda when available, else cpu.
    """

    resolved = resolve_checkpoint(id_or_dir)
    model_type = encoder_model_type(resolved.root, str(id_or_dir))
    content_hash = folder_hash(resolved.root)
    if verify is not None:
        verify(content_hash)
    if device is None:
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    # PyTorchModelHubMixin prints "Loading weights from local directory" on every load; workers repeat it
    with contextlib.redirect_stdout(io.StringIO()):
        model = _ENCODERS[model_type](Path(resolved.root), device)
    return model, resolved, content_hash


def _load_vaegan(root: Path, device: str):
    from ldt.models.vae import VAEGAN, VAEGANConfig  # lazy: a registry loader, torch only for the encoder used

    # `"latent_channels": "four"`: one line naming the file and field, not int()'s ValueError in from_pretrained
    check_config_types(read_json(root / "config.json"), VAEGANConfig, root / "config.json")
    check_safetensors(root / "model.safetensors")  # truncated / corrupt weights: one line naming the file

    return VAEGAN.from_pretrained(str(root), strict=True).to(device).eval()


register_encoder("vaegan", _load_vaegan)

__all__ = ["LatentEncoder", "register_encoder", "unregister_encoder", "encoder_types", "load_encoder",
           "encoder_model_type"]
