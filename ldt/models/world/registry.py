"""The registry of world models (latent dynamics, `ldt train-world-model --model TYPE`) and their loader.

name (its config's model_type) -> a zero-argument loader returning (model class, config class, presets). A new
dynamics model is one module (a config dataclass with `model_type`, to_dict / from_dict, and a PyTorchModelHubMixin
model with WorldModel's `predict`) plus one `register_world_model` line; the dream and the trainers look the type
up, never a class. ldt.models.registry re-exports these calls beside the policies' registry.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ldt.core.errors import ContractError

_WORLD: dict[str, Callable[[], tuple[Any, Any, dict]]] = {}


def register_world_model(name: str, loader: Callable[[], tuple[Any, Any, dict]], *, replace: bool = False) -> None:
    if name in _WORLD and not replace:
        raise ValueError(f"world model type {name!r} is already registered")
    _WORLD[name] = loader


def unregister_world_model(name: str) -> None:
    _WORLD.pop(name, None)


def world_model_types() -> tuple[str, ...]:
    return tuple(_WORLD)


def world_model_entry(name: str) -> tuple[Any, Any, dict]:
    """(model class, config class, presets) of a world model type; a ContractError names the registered ones."""
    loader = _WORLD.get(name)
    if loader is None:
        raise ContractError(f"unknown world model type {name!r}; choose from {', '.join(_WORLD)} (a checkpoint of "
                            "`ldt train-world-model`)")
    return loader()


def _world_ensemble():
    from ldt.models.world import PRESETS, WorldModel, WorldModelConfig

    return WorldModel, WorldModelConfig, PRESETS


register_world_model("world-model", _world_ensemble)


def load_world_model(id_or_dir: str):
    """(world model in eval mode, its checkpoint folder) from a folder or Hub id; its class is the registered one
    of its config's model_type (ldt.models.registry's world models)."""
    from ldt.hub import resolve_checkpoint

    resolved = resolve_checkpoint(id_or_dir)
    config = Path(resolved.root) / "config.json"
    model_type = json.loads(config.read_text()).get("model_type") if config.is_file() else None
    if model_type not in world_model_types():
        raise ContractError(f"{id_or_dir}: not a world model (config.json model_type {model_type!r}, not one of "
                            f"{', '.join(world_model_types())}); train one with `ldt train-world-model`")
    model_cls = world_model_entry(model_type)[0]
    with contextlib.redirect_stdout(io.StringIO()):  # PyTorchModelHubMixin: "Loading weights from local directory"
        model = model_cls.from_pretrained(str(resolved.root)).eval()
    return model, Path(resolved.root)


__all__ = ["register_world_model", "unregister_world_model", "world_model_entry", "world_model_types",
           "load_world_model"]
