"""Where a checkpoint folder records what was chosen on validation seeds, for both kinds `ldt eval` runs.

An ldt checkpoint keeps it in its config.json (`val_seeds`, the search); a LeRobot pretrained_model keeps its
config.json LeRobot's own (draccus refuses an unknown key), so the same record goes beside it in
ldt_selection.json, which ldt.policies.lerobot_policy reads. Either way the validation seeds of every search
are kept (merged), so `ldt eval` refuses all of them.
"""

from __future__ import annotations

import json
from pathlib import Path

from ldt.policies.lerobot_policy import SELECTION, is_lerobot_folder
from ldt.core.runs import atomic_write_text


def policy_spec(folder: Path) -> str:
    """The `ldt eval --policy` spec of a checkpoint folder: `lerobot:FOLDER` for a LeRobot one."""
    return f"lerobot:{folder}" if is_lerobot_folder(folder) else str(folder)


def record_choice(folder: Path, val_seeds: list[int], **fields) -> None:
    """Add `fields` and the validation seeds they were chosen on to the folder's record (atomic: a kill keeps
    the old record whole)."""
    folder = Path(folder)
    path = folder / (SELECTION if is_lerobot_folder(folder) else "config.json")
    record = json.loads(path.read_text()) if path.is_file() else {}
    record.update(fields, val_seeds=sorted(set(record.get("val_seeds") or []) | {int(s) for s in val_seeds}))
    atomic_write_text(path, json.dumps(record, indent=2) + "\n")


__all__ = ["policy_spec", "record_choice"]
