"""A shard job that sits in one long C call holding the GIL, as a worker inside a video write does.

Module-level (not in a test) so that datatrove's forkserver workers can unpickle it by name.
"""

import os
import re
from dataclasses import dataclass
from pathlib import Path


@dataclass
class BusyShard:
    folder: str

    def describe(self, rank: int, world_size: int) -> str:
        return f"busy {rank}"

    def __call__(self, rank: int, world_size: int) -> None:
        (Path(self.folder) / f"busy-{rank}.pid").write_text(str(os.getpid()))
        re.match(r"(a+)+$", "a" * 30 + "b")  # ~1 min in the regex engine, which never lets go of the GIL
