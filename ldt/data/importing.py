"""`ldt import`: someone else's LeRobotDataset v3.0 made into an ldt raw dataset, its videos copied as they are.

What ldt needs beyond a camera, an action and a reward is computed or filled: `return_to_go` from the rewards,
`next.done` at each episode's end, `next.truncated` false, `seed` -1 (no env seed is known), `policy_index` 0 or
the values of a column the user names. meta/ldt.json says which were filled and how, and where the data came
from. The columns are added with lerobot's own `dataset_tools.modify_features`, which rewrites each parquet file
once and copies the video files byte for byte, so the frames ldt trains on are the source's own.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ldt.cards.datasets import write_imported_card
from ldt.core.atomic import atomic_dir
from ldt.core.errors import ContractError
from ldt.core.runs import claim, write_marker
from ldt.core.thirdparty import quiet_lerobot_bars
from ldt.data.contracts import (COMMON_FEATURES, IMPORTED, base_meta, check_ldt_dataset, dataset_hash,
                                return_to_go, write_ldt_meta)
from ldt.env.factory import Renderer
from ldt.hub import resolve_dataset

CAMERA_DTYPES = ("video", "image")


@dataclass
class ImportPlan:
    """What to read from the source: its camera and the columns that hold the reward, the ends and the policy."""

    image_key: str
    reward_key: str
    done_key: str | None  # None: the last frame of each episode is its end
    policy_key: str | None  # None: one behaviour policy, index 0


def _shape(spec: dict) -> tuple:
    return tuple(int(s) for s in spec.get("shape", ()))


def _is_scalar(spec: dict) -> bool:
    return _shape(spec) in ((), (1,))


def plan_import(info: dict, image_key: str | None, reward_key: str, done_key: str | None,
                policy_key: str | None) -> tuple[ImportPlan, list[str]]:
    """The plan, and every requirement the source misses (all of them: the user fixes them in one round)."""
    features, problems = info.get("features") or {}, []
    version = str(info.get("codebase_version", "?"))
    if not version.startswith("v3."):
        problems.append(f"codebase_version {version}: ldt reads LeRobotDataset v3.0 (lerobot's "
                        "`convert_dataset_v21_to_v30` converts older ones)")
    cameras = sorted(k for k, f in features.items() if f.get("dtype") in CAMERA_DTYPES)
    if image_key is None and len(cameras) == 1:
        image_key = cameras[0]
    if image_key is None:
        problems.append("no camera (a video feature) to take frames from" if not cameras else
                        f"{len(cameras)} cameras ({', '.join(cameras)}): choose one with --image-key")
    elif image_key not in features:
        problems.append(f"no feature {image_key!r} for --image-key (cameras: {', '.join(cameras) or 'none'})")
    else:
        spec = features[image_key]
        if spec.get("dtype") != "video":
            problems.append(f"{image_key!r} is stored as {spec.get('dtype')}, not video (lerobot's "
                            "`lerobot-edit-dataset --operation.type convert_to_video` converts it)")
        elif len(_shape(spec)) != 3 or _shape(spec)[-1] != 3:
            problems.append(f"{image_key!r} has shape {_shape(spec)}, expected (height, width, 3) RGB")
    if "action" not in features:
        problems.append("no feature 'action' (CarRacing's steer, gas, brake)")
    reward = features.get(reward_key)
    if reward is None:
        problems.append(f"no reward feature {reward_key!r} (name yours with --reward-key)")
    elif not (_is_scalar(reward) and str(reward.get("dtype")).startswith(("float", "int"))):
        problems.append(f"reward {reward_key!r} is {reward.get('dtype')} {_shape(reward)}, expected a number (1,)")
    if done_key is None and "next.done" in features:
        done_key = "next.done"
    if done_key is not None and done_key not in features:
        problems.append(f"no feature {done_key!r} for --done-key")
    if policy_key is not None and (policy_key not in features or not _is_scalar(features[policy_key])):
        problems.append(f"no scalar feature {policy_key!r} for --policy-key")
    # ldt's own columns, where the source has them, must be ldt's; the action too: ldt's policies drive CarRacing
    for name, spec in COMMON_FEATURES.items():
        got = features.get(name)
        if got is not None and (got.get("dtype") != spec["dtype"] or _shape(got) != spec["shape"]):
            problems.append(f"the source's {name!r} is {got.get('dtype')} {_shape(got)}, but ldt's is "
                            f"{spec['dtype']} {spec['shape']}" + (" (steer, gas, brake)" * (name == "action")))
    return ImportPlan(image_key or "", reward_key, done_key, policy_key), problems


def _read_rows(root: Path, names: list[str]) -> pd.DataFrame:
    """The columns of every data file, in the order dataset_tools walks them (sorted file paths)."""
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise ContractError(f"{root}: no parquet files under data/")
    return pd.concat([pd.read_parquet(f, columns=names) for f in files], ignore_index=True)


def _flat(values: pd.Series) -> np.ndarray:
    """A scalar column stored as numbers or as one-element lists, as (N,)."""
    return np.asarray([v[0] if isinstance(v, (list, tuple, np.ndarray)) else v for v in values])


def _columns(root: Path, plan: ImportPlan, features: dict) -> tuple[dict[str, tuple[np.ndarray, dict]], dict]:
    """The columns to add (values in the walk order, spec) and how each was made, for meta/ldt.json."""
    extra = [k for k in (plan.reward_key, plan.done_key, plan.policy_key) if k]
    rows = _read_rows(root, list(dict.fromkeys(["episode_index", "frame_index", "index", *extra])))
    if not np.all(np.isfinite(reward := _flat(rows[plan.reward_key]).astype(np.float64))):
        raise ContractError(f"{root}: reward {plan.reward_key!r} holds NaN or inf")
    order = np.lexsort((rows["frame_index"].to_numpy(), rows["episode_index"].to_numpy()))
    episodes = rows["episode_index"].to_numpy()[order]
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    ends = np.r_[starts[1:], len(order)]
    rtg, last = np.empty(len(rows), np.float32), np.zeros(len(rows), bool)
    for lo, hi in zip(starts, ends):
        rows_of_episode = order[lo:hi]
        rtg[rows_of_episode] = return_to_go(reward[rows_of_episode])
        last[rows_of_episode[-1]] = True
    made, how = {}, {}

    def add(name: str, values: np.ndarray, said: str) -> None:
        if name not in features:
            spec = COMMON_FEATURES[name]
            made[name] = (values.astype(spec["dtype"]).reshape(-1, 1), dict(spec))
            how[name] = said

    add("next.reward", reward, f"copied from {plan.reward_key!r}")
    add("return_to_go", rtg, f"computed: the sum of {plan.reward_key!r} from each frame to its episode's end")
    add("next.done", _flat(rows[plan.done_key]).astype(bool) if plan.done_key else last,
        f"copied from {plan.done_key!r}" if plan.done_key else "true on each episode's last frame")
    add("next.truncated", np.zeros(len(rows), bool), "false: the source records no truncation")
    add("seed", np.full(len(rows), -1, np.int64), "-1: the source records no env seed")
    if plan.policy_key:
        values = _flat(rows[plan.policy_key])
        labels, index = np.unique(values, return_inverse=True)
        add("policy_index", index, f"the rank of {plan.policy_key!r} among its {len(labels)} values")
        how["policies"] = [str(v) for v in labels]
    else:
        add("policy_index", np.zeros(len(rows), np.int64), "0: one behaviour policy, the source's")
    return made, how


def _policy_table(source: str, how: dict) -> list[dict]:
    labels = how.get("policies")
    if labels is None:
        return [{"index": 0, "spec": f"imported:{source}"}]
    return [{"index": i, "spec": f"imported:{source}#{label}"} for i, label in enumerate(labels)]


def import_dataset(src: str, out: str | Path, image_key: str | None = None, reward_key: str = "next.reward",
                   done_key: str | None = None, policy_key: str | None = None, repo_id: str | None = None) -> dict:
    """Write the ldt raw dataset made from LeRobotDataset `src` (Hub id or folder) to `out`; returns a summary."""
    from lerobot.datasets.dataset_tools import modify_features, recompute_stats  # lazy: lerobot is slow to import
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = Path(out)
    claim(out, "import", resume=False, create=False)  # refused if it holds anything; nothing is written there yet
    resolved = resolve_dataset(src)
    info_path = resolved.root / "meta" / "info.json"
    if not info_path.is_file():
        raise ContractError(f"{src}: no meta/info.json; not a LeRobotDataset")
    info = json.loads(info_path.read_text())
    plan, problems = plan_import(info, image_key, reward_key, done_key, policy_key)
    if problems:
        raise ContractError(f"{src}: cannot import ({len(problems)} problem{'s' * (len(problems) > 1)}): "
                            + "; ".join(problems))
    features = info["features"]
    made, how = _columns(resolved.root, plan, features)
    repo_id = repo_id or f"local/{out.name}"
    source = {**resolved.record(), "content_hash": dataset_hash(resolved.root)}
    with atomic_dir(out, create=False) as tmp:  # written beside --out and swapped in whole
        source_ds = LeRobotDataset(f"local/{resolved.root.name}" if resolved.local else resolved.repo_id,
                                   root=resolved.root, revision=resolved.revision)
        with quiet_lerobot_bars():
            new = modify_features(source_ds, add_features=made, output_dir=tmp, repo_id=repo_id) if made else None
        if new is None:  # the source has every ldt column already: a byte-for-byte copy
            import shutil

            shutil.copytree(resolved.root, tmp, ignore=shutil.ignore_patterns(".cache", "README.md", ".ldt*"))
        else:
            recompute_stats(new)  # modify_features writes no stats for an added feature
        meta = {**base_meta("raw", Renderer.STOCK), "fps": int(info["fps"]), "image_key": plan.image_key,
                "policies": _policy_table(resolved.repo_id, how),
                IMPORTED: {"source": source, "codebase_version": info.get("codebase_version"),
                           "robot_type": info.get("robot_type"), "image_key": plan.image_key,
                           "reward_key": plan.reward_key, "done_key": plan.done_key, "policy_key": plan.policy_key,
                           "filled": {k: v for k, v in how.items() if k != "policies"}}}
        write_ldt_meta(tmp, meta)
        check_ldt_dataset(tmp, "raw", f"imported {src}")  # what every later verb will check, before the swap
        write_imported_card(tmp, repo_id, meta)
        write_marker(tmp, "import")
    return {"episodes": int(info["total_episodes"]), "frames": int(info["total_frames"]), "fps": int(info["fps"]),
            "image_key": plan.image_key, "filled": sorted(made), "out": str(out)}


__all__ = ["ImportPlan", "plan_import", "import_dataset"]
