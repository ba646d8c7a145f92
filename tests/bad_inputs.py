"""Test helpers for tests/test_safety.py: tree hashes, broken copies of fixtures, and a kill-during-save runner.

Run as a script, it is `ldt` with `torch.save` slowed down for a kill -9 test:

    python tests/bad_inputs.py --hang-at-save N --signal FILE -- train dt --dataset ... --out ...

The N-th `torch.save` call of the process (accelerate's optimizer.bin, train-vae's state.pt, ...) writes half
of its bytes to the destination, touches FILE and then sleeps, so the test can kill the process in the middle
of a save and check that `--resume` still works.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import sys
import time
from pathlib import Path


def tree_hash(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under `root` (empty when it does not exist)."""
    root = Path(root)
    if not root.exists():
        return {}
    if root.is_file():
        return {root.name: hashlib.sha256(root.read_bytes()).hexdigest()}
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return Path(dst)


def set_latent_value(root: Path, column: str, row: int, value: float) -> None:
    """Overwrite one row of a float column of a latent dataset's parquet (the whole vector for a vector column)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = sorted((Path(root) / "data").glob("chunk-*/file-*.parquet"))[0]
    table = pq.read_table(path)
    col = table.column(column).combine_chunks()
    index = table.column("index").to_numpy()
    pos = int(np.flatnonzero(index == row)[0])
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        values = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1).copy()
        values[pos, :] = value
        new = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), pa.float32()), values.shape[1])
        if pa.types.is_list(col.type):
            new = pa.array(values.tolist(), col.type)
    else:
        values = col.to_numpy(zero_copy_only=False).copy()
        values[pos] = value
        new = pa.array(values, col.type)
    table = table.set_column(table.schema.get_field_index(column), column, new)
    pq.write_table(table, path)


def truncate(path: Path, fraction: float = 0.5) -> None:
    data = Path(path).read_bytes()
    Path(path).write_bytes(data[: int(len(data) * fraction)])


def edit_json(path: Path, fn) -> None:
    path = Path(path)
    path.write_text(json.dumps(fn(json.loads(path.read_text())), indent=2))


def _hang_at_save(n: int, signal: Path) -> None:
    import torch

    real_save = torch.save
    calls = [0]

    def save(obj, f, *args, **kwargs):
        calls[0] += 1
        if calls[0] != n:
            return real_save(obj, f, *args, **kwargs)
        buf = io.BytesIO()
        real_save(obj, buf, *args, **kwargs)
        data = buf.getvalue()
        with open(f, "wb") as fh:  # half a file, as a kill in the middle of the write leaves it
            fh.write(data[: len(data) // 2])
            fh.flush()
        Path(signal).write_text(str(f))
        time.sleep(600)

    torch.save = save


if __name__ == "__main__":
    argv = sys.argv[1:]
    split = argv.index("--")
    opts, ldt_args = argv[:split], argv[split + 1:]
    n = int(opts[opts.index("--hang-at-save") + 1])
    _hang_at_save(n, Path(opts[opts.index("--signal") + 1]))
    from ldt.cli.main import main

    sys.exit(main(ldt_args))
