"""Type checks of a checkpoint's config.json against its dataclass, so a mistyped value is one line, not a traceback.

Every checkpoint type (encoder, dt/bc/reinformer, d3rlpy peers, SB3 policies) loads its config through
`check_config_types` before building anything: `"latent_channels": "four"` is refused naming the file and the
field, where the dataclass's own `int(...)` would raise a bare ValueError deep inside `from_pretrained`.
Ranges stay the dataclass's business (`__post_init__`); this only checks JSON types.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from pathlib import Path

from ldt.core.errors import DataError

_PLAIN = {int: (int,), float: (int, float), bool: (bool,), str: (str,), dict: (dict,), list: (list,),
          tuple: (list, tuple)}  # JSON has no tuple: a tuple field comes back as a list


@functools.lru_cache(maxsize=None)
def _hints(config_cls) -> dict:
    return typing.get_type_hints(config_cls)


def _matches(value, hint) -> bool:
    """Whether a JSON value fits a type hint; unknown hints (Any, classes) pass, as nothing can be said."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return value is None
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if hint in _PLAIN:
        # a bool is an int to Python, but `"steps": true` is a typo, not a count
        return isinstance(value, _PLAIN[hint]) and not (hint in (int, float) and isinstance(value, bool))
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(_matches(v, a) for v, a in zip(value, args))
        item = args[0] if args else typing.Any
        return all(_matches(v, item) for v in value)
    if origin is dict:
        return isinstance(value, dict) and all(_matches(v, args[1]) for v in value.values()) if args else \
            isinstance(value, dict)
    return True


def _describe(hint) -> str:
    if hint in _PLAIN or hint is type(None):
        return "None" if hint is type(None) else hint.__name__
    return str(hint).replace("typing.", "").replace("NoneType", "None")


def check_config_types(data: dict, config_cls, path: str | Path) -> None:
    """Refuse a config.json value whose JSON type is not its dataclass field's, naming the file and the field.

    Fields the file does not hold keep their defaults; keys the dataclass does not know are left to the caller.
    """
    hints = _hints(config_cls)
    for f in dataclasses.fields(config_cls):
        if f.name in data and not _matches(data[f.name], hints.get(f.name, typing.Any)):
            raise DataError(f"{path}: {f.name} must be {_describe(hints[f.name])}, got {data[f.name]!r}")


__all__ = ["check_config_types"]
