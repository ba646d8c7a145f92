"""argparse `type=` functions: a bad number is refused at parse time, in argparse's one line naming the flag.

argparse turns the `ArgumentTypeError` raised here into `ldt VERB: error: argument --flag: MESSAGE` (exit 2),
so every verb validates its counts, sizes, seeds and returns the same way, before anything is read or written.

    parser.add_argument("--steps", type=positive_int)          # >= 1
    parser.add_argument("--seed", type=nonneg_int)             # >= 0
    parser.add_argument("--target-return", type=finite_float)  # not nan / inf
"""

from __future__ import annotations

import argparse
import math

from ldt.core.errors import ContractError


def _int(text: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """A count or size: an integer >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonneg_int(text: str) -> int:
    """A seed or an offset: an integer >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def finite_float(text: str) -> float:
    """Any real number except nan / inf (e.g. a target return)."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A rate, a length of time: a finite number > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value:g}")
    return value


def nonneg_float(text: str) -> float:
    """A weight or a fraction that may be zero: a finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value:g}")
    return value



def _fraction(text: str, ends: bool) -> float:
    value = finite_float(text)
    if not (0.0 <= value <= 1.0 if ends else 0.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f"must be {'' if ends else 'strictly '}between 0 and 1, got {value}")
    return value


def open_unit(text: str) -> float:
    """A fraction strictly between 0 and 1 (a holdout share, an expectile)."""
    return _fraction(text, ends=False)


def unit_interval(text: str) -> float:
    """A probability: 0 <= x <= 1."""
    return _fraction(text, ends=True)


def comma_list(text: str | None, flag: str, kind=float) -> list | None:
    """`1,2.5,3` -> [1.0, 2.5, 3.0] (`kind` each); None or empty -> None. A bad item is one line naming `flag`."""
    if not text:
        return None
    try:
        return [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ContractError(f"{flag} must be comma-separated numbers, got {text!r}") from None


def index_set(text: str | None, flag: str) -> list[int] | None:
    """`2,0,2` -> [0, 2]: sorted distinct indices (e.g. behaviour-policy indices); None or empty -> None."""
    if not text:
        return None
    try:
        return sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise ContractError(f"{flag} must be comma-separated integers, got {text!r}") from None


__all__ = ["positive_int", "nonneg_int", "finite_float", "positive_float", "nonneg_float", "comma_list",
           "index_set", "open_unit", "unit_interval"]
