"""The real prefixes a dream starts from, kept beside a world model's weights (`dream_starts.safetensors`).

A dream reads only the first PREFIX real steps of a held-out episode (ldt.evaluation.dream), yet reading them from
the latent dataset means loading every episode of it (~3 CPU-s at 303 episodes) and having the dataset at hand: a
world model pulled from the Hub without its data could not dream. `ldt train-world-model` therefore writes those
steps (PREFIX + 1 rows per held-out episode longer than PREFIX: the extra row tells a dream the episode went on),
~0.6 MB at 303 episodes; `load_starts` gives them back as `Transitions` for `DreamBatch`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ldt.core.errors import DataError
from ldt.data.transitions import Transitions

STARTS_FILE = "dream_starts.safetensors"
_KEYS = ("z", "a", "r", "prev_r", "term", "episode", "length")


def save_starts(out: Path, data: Transitions, episodes: list[int], prefix: int) -> int:
    """Write the first `prefix` + 1 rows of each of `episodes` that is longer than `prefix`; how many episodes."""
    from safetensors.torch import save_file

    rows, eps, lengths = [], [], []
    for e in episodes:
        er = data.rows_of([e])
        if len(er) > prefix:
            rows.append(er[:prefix + 1])
            eps.append(int(e))
            lengths.append(prefix + 1)
    if not rows:
        return 0
    idx = torch.from_numpy(np.concatenate(rows))
    tensors = {"z": data.z[idx], "a": data.a[idx], "r": data.r[idx], "prev_r": data.prev_r[idx],
               "term": data.term[idx], "episode": torch.tensor(eps, dtype=torch.int64),
               "length": torch.tensor(lengths, dtype=torch.int64)}
    tmp = Path(out) / (STARTS_FILE + ".tmp")
    save_file({k: v.contiguous().cpu() for k, v in tensors.items()}, str(tmp))
    tmp.replace(Path(out) / STARTS_FILE)  # whole or not at all
    return len(eps)


def load_starts(root: Path) -> Transitions | None:
    """The stored prefixes as `Transitions` (None where the checkpoint has none: an older one reads its dataset)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(root) / STARTS_FILE
    if not path.is_file():
        return None
    try:
        t = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise DataError(f"{path}: corrupt dream starts ({str(err).splitlines()[0]})") from None
    if set(t) != set(_KEYS):
        raise DataError(f"{path}: dream starts hold {sorted(t)}, expected {sorted(_KEYS)}")
    lengths = t["length"].numpy()
    firsts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    start = np.repeat(firsts, lengths)
    return Transitions(z=t["z"], a=t["a"], r=t["r"], prev_r=t["prev_r"], term=t["term"], start=start,
                       end=start + np.repeat(lengths, lengths), episode=np.repeat(t["episode"].numpy(), lengths))


__all__ = ["STARTS_FILE", "load_starts", "save_starts"]
