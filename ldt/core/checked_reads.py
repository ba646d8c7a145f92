"""Checked reads of what a run saved: a corrupt or hand-edited file is one line naming it, not a traceback.

`read_json` (a JSON file of the expected top-level type), `check_safetensors` (a weights file's header),
`load_training_state` (accelerate's saved state of a resumable trainer).
"""

from __future__ import annotations

import json
from pathlib import Path

from ldt.core.errors import DataError


def read_json(path: Path, kind: type = dict, what: str = "JSON") -> dict | list:
    """`path` parsed as JSON whose top level is `kind`; a DataError naming the file otherwise."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: missing") from None
    except (UnicodeDecodeError, ValueError) as err:
        raise DataError(f"{path}: not valid {what} ({_first_line(err)})") from None
    if not isinstance(data, kind):
        raise DataError(f"{path}: expected a JSON {'object' if kind is dict else kind.__name__}, "
                        f"got {type(data).__name__}")
    return data


def check_safetensors(path: Path) -> None:
    """Refuse a truncated or corrupt weights file with one line naming it (reads the header only)."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: missing")
    try:
        with safe_open(str(path), framework="pt") as fh:
            fh.keys()
    except (SafetensorError, OSError, ValueError) as err:
        raise DataError(f"{path}: corrupt weights file ({_first_line(err)})") from None


def load_training_state(accelerator, state_dir: Path) -> None:
    """accelerate's `load_state`, with a truncated or corrupt file refused in one line naming the folder.

    Saves are atomic now (`swap_in`), but a folder written by an older ldt may hold a half-written file.
    """
    import pickle

    from safetensors import SafetensorError

    state_dir = Path(state_dir)
    try:
        accelerator.load_state(str(state_dir))
    except (EOFError, pickle.UnpicklingError, SafetensorError, RuntimeError, OSError) as err:
        if isinstance(err, RuntimeError) and not _looks_corrupt(err):
            raise  # a real bug (e.g. a shape mismatch in our own code) keeps its traceback
        raise DataError(f"{state_dir}: unreadable training state ({_first_line(err)}); the run cannot be "
                        "resumed from it") from None


def _looks_corrupt(err: BaseException) -> bool:
    text = str(err).lower()
    return any(w in text for w in ("pytorchstreamreader", "zip archive", "central directory", "unexpected eof",
                                   "truncated", "invalid header", "corrupt"))


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


__all__ = ["read_json", "check_safetensors", "load_training_state"]
