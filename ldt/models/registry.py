"""The registry of offline latent policies (dt, bc, bc-mlp, ...): model type -> (model class, config class, presets).

A new offline method is one module (a config dataclass with `model_type`, a `PyTorchModelHubMixin` model whose
`act(batch)` returns actions) plus one `register_model` line below. `ldt train MODEL`, the checkpoint loader of
`ldt eval` and `ldt.policies.make_policy` all look model types up here, never in the trainer.

Entries are registered lazily (a loader that imports the module on first use), so importing this module, and
`ldt --help`, stays cheap.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

from ldt.core.errors import ContractError, UsageError

# name -> a zero-argument loader returning (model class, config class, presets)
_REGISTRY: dict[str, Callable[[], tuple[Any, Any, dict]]] = {}
# model types that bring their own training loop (`ldt train` hands them the run): name -> a loader of it
_TRAINERS: dict[str, Callable[[], Callable]] = {}


def register_model(name: str, model_cls: Any = None, config_cls: Any = None, presets: dict | None = None, *,
                   loader: Callable[[], tuple[Any, Any, dict]] | None = None, replace: bool = False,
                   trainer: Callable[[], Callable] | None = None) -> None:
    """Register an offline model type: either the classes themselves or a `loader` that imports them on demand.

    `trainer`, for a type with its own training loop, loads that loop: `train(model_type, dataset, out, **kw)`
    (ldt.training.offline calls it instead of its own); the model class itself then knows nothing of training.

    `presets` maps a preset name (`tiny`, `cpu`, `paper`) to config-field overrides. A name registered twice
    is refused unless `replace=True` (two modules claiming one type is a bug).
    """
    if name in _REGISTRY and not replace:
        raise ValueError(f"model type {name!r} is already registered")
    if loader is None:
        if model_cls is None or config_cls is None:
            raise ValueError("register_model needs model_cls and config_cls, or a loader")
        entry = (model_cls, config_cls, dict(presets or {}))
        loader = lambda: entry  # noqa: E731
    _REGISTRY[name] = loader
    if trainer is not None:
        _TRAINERS[name] = trainer
    else:
        _TRAINERS.pop(name, None)


def unregister_model(name: str) -> None:
    """Remove a model type (tests that register a temporary one clean up with this)."""
    _REGISTRY.pop(name, None)
    _TRAINERS.pop(name, None)


def model_types() -> tuple[str, ...]:
    """The registered model type names, in registration order."""
    return tuple(_REGISTRY)


class _ModelTypes:
    """A live, tuple-like view of the registered names: `"dt" in MODEL_TYPES`, `", ".join(MODEL_TYPES)`."""

    def __iter__(self):
        return iter(model_types())

    def __contains__(self, name: object) -> bool:
        return name in _REGISTRY

    def __len__(self) -> int:
        return len(_REGISTRY)

    def __getitem__(self, i):
        return model_types()[i]

    def __repr__(self) -> str:
        return repr(model_types())


MODEL_TYPES = _ModelTypes()


def model_entry(name: str) -> tuple[Any, Any, dict]:
    """(model class, config class, presets) of a registered model type; a ContractError names the valid ones."""
    loader = _REGISTRY.get(name)
    if loader is None:
        raise ContractError(f"unknown model type {name!r}; choose from {', '.join(model_types())}")
    return loader()


def model_trainer(name: str) -> Callable | None:
    """The training loop a model type registered (`trainer=`), or None: ldt.training.offline's own loop trains it."""
    model_entry(name)  # an unknown name: the one-line error naming the valid ones (and d3rlpy's extra)
    loader = _TRAINERS.get(name)
    return loader() if loader is not None else None


def _dt():
    from ldt.models.dt import PRESETS, DecisionTransformer, DTConfig

    return DecisionTransformer, DTConfig, PRESETS


def _bc(kind: str):
    def load():
        from ldt.models.bc import PRESETS, BCConfig, BCMLPConfig, bc_model_class, mlp_presets

        if kind == "bc-mlp":
            return bc_model_class(kind), BCMLPConfig, mlp_presets(PRESETS)
        return bc_model_class(kind), BCConfig, PRESETS

    return load


register_model("dt", loader=_dt)
register_model("bc", loader=_bc("bc"))
register_model("bc-mlp", loader=_bc("bc-mlp"))
def _reinformer():
    from ldt.models.dt import reinformer_entry

    return reinformer_entry()


register_model("reinformer", loader=_reinformer)


def _peer(model_type: str):
    """d3rlpy's offline-RL peers (ldt.models.peers; d3rlpy loaded on use). d3rlpy is the optional extra `ldt[peers]`:
    without it the first use is a one-line error naming the extra, not an ImportError deep in a trainer."""
    def load():
        if importlib.util.find_spec("d3rlpy") is None:
            raise UsageError(f"model type {model_type!r} needs d3rlpy, which is not installed: pip install "
                             "'ldt[peers]' then pip install --no-deps d3rlpy==2.8.1 (why: pyproject.toml)")
        from ldt.models.peers import registry_entry

        return registry_entry(model_type)()

    return load


def _peer_trainer():
    from ldt.training.peers import train

    return train


for _name in ("iql", "cql", "td3bc", "d3rlpy-dt", "mopo"):  # ldt.models.peers.PEER_TYPES (d3rlpy not imported here)
    register_model(_name, loader=_peer(_name), trainer=_peer_trainer)


# ---- world models: latent dynamics (`ldt train-world-model --model TYPE`), not policies: their registry lives with
# them (ldt.models.world.registry, so a trainer that dreams needs no policy registry); its calls are re-exported here
from ldt.models.world.registry import (register_world_model, unregister_world_model, world_model_entry,  # noqa: E402
                                       world_model_types)

__all__ = ["register_model", "unregister_model", "model_entry", "model_trainer", "model_types", "MODEL_TYPES",
           "register_world_model", "unregister_world_model", "world_model_entry", "world_model_types"]
