"""The published dataset of `ldt collect` and its pending parts: merged into OUT whole, by rename.

lerobot cannot read a dataset before `finalize()`, so nothing is ever appended to OUT in place: finished
episodes wait as parts (ldt/collect/recording.py) and `merge_parts` merges OUT and them with lerobot's
`aggregate_datasets` into a new folder that replaces OUT by rename (a local merge; pushing to the Hub is
`ldt push`). `recover_swap` finishes or undoes a merge a kill cut between its two renames.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from ldt.cards.datasets import episode_summary, write_raw_card
from ldt.data.contracts import COLLECT_FEATURES, ContractError, check_features, write_ldt_meta
from ldt.core.diskfull import guard
from ldt.core.locks import publishing
from ldt.core.runs import write_marker


def _features_of(root: Path) -> dict:
    info = json.loads((root / "meta" / "info.json").read_text())
    return info["features"]


def is_dataset(root: Path) -> bool:
    return (root / "meta" / "info.json").exists()


def check_same_features(root: Path) -> None:
    """A resumed dataset must have been written with exactly the features collect writes now."""
    feats = _features_of(root)
    try:
        # no optional features here: episodes with and without observation.state cannot be merged
        check_features(feats, COLLECT_FEATURES, str(root))
    except ContractError as err:
        raise ContractError(f"{root} was written with other features: {str(err).split(': ', 1)[1]}") from None
    extra = set(feats) - set(COLLECT_FEATURES) - {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    if extra:
        raise ContractError(f"{root} was written with other features: unexpected {sorted(extra)}")


def recover_swap(out: Path) -> None:
    """Finish or undo a merge that a crash interrupted between its two renames."""
    old = out.with_name(out.name + ".old")
    if old.exists():
        if out.exists():
            shutil.rmtree(old)
        else:
            old.rename(out)
    for stale in out.parent.glob(out.name + ".publish-*"):
        shutil.rmtree(stale, ignore_errors=True)


def merge_parts(out: Path, parts: Path, meta: dict, repo_id: str, pattern: str = "ep-*") -> int:
    """Merge OUT and the finished parts into a new dataset and swap it in; returns the episodes merged."""
    from lerobot.datasets.aggregate import aggregate_datasets  # lazy: lerobot is slow to import

    from ldt.core.thirdparty import quiet_lerobot_bars

    part_dirs = sorted(p for p in parts.glob(pattern) if p.is_dir())  # shards too (ldt.collect.shards)
    if not part_dirs:
        return 0
    sources = ([out] if is_dataset(out) else []) + part_dirs
    staging = out.with_name(f"{out.name}.publish-{os.getpid()}")
    if staging.exists():
        shutil.rmtree(staging)
    # a full disk mid-merge: one line, the half-merged copy removed; OUT and the parts stay for --resume
    with guard(out, staging, kept=f"the published {out.name} and the pending episodes are kept"):
        with quiet_lerobot_bars():  # collect's own bar counts the episodes
            aggregate_datasets(repo_ids=[f"ldt/{p.name}" for p in sources], aggr_repo_id=repo_id,
                               roots=sources, aggr_root=staging)
        write_ldt_meta(staging, meta)
        write_marker(staging, "collect")  # the published folder stays owned by collect (ldt.core.runs)
        write_raw_card(staging, repo_id, meta, episode_summary(staging))
    old = out.with_name(out.name + ".old")
    with publishing(out):  # readers of OUT (ldt.core.locks) finish loading the old copy first; none sees a mix
        if out.exists():
            out.rename(old)
        staging.rename(out)
    if old.exists():
        shutil.rmtree(old)
    for p in part_dirs:  # only now: until the swap, the parts were the only copy
        shutil.rmtree(p)
    return len(part_dirs)


__all__ = ["is_dataset", "check_same_features", "recover_swap", "merge_parts"]
