"""`ldt merge` and `ldt split`: lerobot's dataset_tools, then meta/ldt.json and the card rewritten to match.

lerobot's own tools (`merge_datasets`, `split_dataset`, `delete_episodes`, `lerobot-edit-dataset`) copy
the frames but drop `meta/ldt.json` and the card, and a plain merge of two `ldt collect` runs is wrong
even with the metadata put back: each run's `policy_index` indexes its own policy table. These verbs
call the same tools and then make the result an ldt dataset again:

- merge: one policy table (identical policies, compared by everything `meta/ldt.json` records about
  them, get one index), every episode's `policy_index` rewritten into it (data, per-episode stats,
  stats.json); two episodes with the same env seed are refused unless `--allow-reused-seeds`, which
  merges them and lists them in `meta/ldt.json` under `reused_seeds`. Raw datasets only: merge the
  raw collections, then encode the result once.
- split: each part keeps the source's metadata (its policy table stays valid) plus where it came from.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from ldt.data.contracts import (LDT_META, ContractError, base_meta, check_ldt_dataset, dataset_hash, read_columns,
                           read_ldt_meta, write_ldt_meta)
from ldt.env.factory import renderer_of_meta
from ldt.core.errors import UsageError
from ldt.core.atomic import atomic_dir
from ldt.cards.datasets import episode_summary, write_latent_card, write_raw_card
from ldt.core.checked_reads import read_json
from ldt.core.runs import refuse_existing, write_marker
from ldt.core.thirdparty import quiet_lerobot_bars
from ldt.hub import resolve_dataset


def add_merge_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="+", metavar="ID_OR_DIR", help="raw ldt datasets to merge (2 or more)")
    parser.add_argument("--out", type=Path, required=True, help="merged dataset folder (must not exist)")
    parser.add_argument("--allow-reused-seeds", action="store_true",
                        help="merge episodes that share an env seed (listed in meta/ldt.json) instead of refusing")
    parser.add_argument("--repo-id", default=None, help="repo id recorded in the metadata and card "
                        "(default local/<out name>)")


def add_split_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="ID_OR_DIR", help="raw or latent ldt dataset to split")
    parser.add_argument("--out", type=Path, required=True, help="folder (must not exist) that gets one dataset per split")
    parser.add_argument("--split", action="append", default=[], metavar="NAME=SPEC", required=True,
                        help="repeatable: NAME=FRACTION (with a point, 0.8: that share of the episodes, in order) "
                             "or NAME=EPISODES (0-9,12)")
    parser.add_argument("--repo-id", default=None, help="repo id prefix recorded in each split's metadata and card "
                        "(-NAME is appended; default local/<out name>)")


def run_merge(args: argparse.Namespace) -> int:
    info = merge_datasets(args.datasets, args.out, repo_id=args.repo_id, allow_reused_seeds=args.allow_reused_seeds)
    print(f"{args.out}: {info['episodes']} episodes, {info['frames']} frames from {len(args.datasets)} datasets; "
          f"{len(info['policies'])} policies")
    for p in info["policies"]:
        print(f"  [{p['index']}] {p['spec']}")
    if info["reused_seeds"]:
        print(f"  {len(info['reused_seeds'])} env seeds are used by more than one episode "
              f"(--allow-reused-seeds; listed in {LDT_META} as reused_seeds)")
    return 0


def run_split(args: argparse.Namespace) -> int:
    info = split_dataset(args.dataset, args.out, parse_splits(args.split), repo_id=args.repo_id)
    for name, eps in info.items():
        print(f"{args.out / name}: {len(eps)} episodes")
    return 0


# ---------------------------------------------------------------- shared


def _resolve(id_or_dir: str):
    return resolve_dataset(id_or_dir)


def _kind(root: Path) -> str:
    """The kind meta/ldt.json claims; "raw" where it is missing, so the one check reports the missing file."""
    return read_ldt_meta(root).get("kind", "raw") if (root / LDT_META).is_file() else "raw"


def _open(resolved, root: Path | None = None):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root or resolved.root)
    return LeRobotDataset(f"local/{root.name}" if resolved is None or resolved.local else resolved.repo_id,
                          root=root, revision=None if resolved is None else resolved.revision)


def _write_card(root: Path, repo_id: str, meta: dict) -> None:
    if meta["kind"] == "raw":
        write_raw_card(root, repo_id, meta, episode_summary(root))
    else:
        info = read_json(root / "meta" / "info.json")
        write_latent_card(root, repo_id, meta, info["total_episodes"], info["total_frames"])


def _quiet() -> None:
    import datasets

    datasets.disable_progress_bars()


# ---------------------------------------------------------------- merge


def _policy_key(policy: dict) -> str:
    """Two policies are the same when everything recorded about them but their index is."""
    return json.dumps({k: v for k, v in policy.items() if k != "index"}, sort_keys=True)


def unify_policies(tables: list[list[dict]]) -> tuple[list[dict], list[list[int]]]:
    """One policy table for several datasets, in order of first appearance, and each old index's new one."""
    merged: list[dict] = []
    where: dict[str, int] = {}
    maps = []
    for table in tables:
        m = []
        for p in table:
            key = _policy_key(p)
            if key not in where:
                where[key] = len(merged)
                merged.append({**p, "index": len(merged)})
            m.append(where[key])
        maps.append(m)
    return merged, maps


def _episodes(root: Path) -> dict[str, np.ndarray]:
    """episode_index, seed and policy_index of each episode (its first frame's), in episode order."""
    cols = read_columns(root, ["episode_index", "frame_index", "seed", "policy_index"])
    first = cols["frame_index"] == 0
    order = np.argsort(cols["episode_index"][first], kind="stable")
    return {k: cols[k][first][order] for k in ("episode_index", "seed", "policy_index")}


def _rewrite_policy_index(root: Path, new_policy_of_episode: np.ndarray) -> None:
    """Set every row's policy_index (data files) and each episode's policy_index stats to the new table's."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    for path in sorted((root / "data").glob("*/*.parquet")):
        table = pq.read_table(path)
        i = table.schema.get_field_index("policy_index")
        new = new_policy_of_episode[table.column("episode_index").to_numpy()]
        table = table.set_column(i, table.schema.field(i), pa.array(new, type=table.schema.field(i).type))
        pq.write_table(table, path)
    prefix = "stats/policy_index/"
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        table = pq.read_table(path)
        value = new_policy_of_episode[table.column("episode_index").to_numpy()].astype(np.float64)
        for name in table.column_names:
            if not name.startswith(prefix) or name.endswith("/count"):
                continue
            # policy_index is constant within an episode: every statistic but std and count is that value
            stat = np.zeros_like(value) if name.endswith("/std") else value
            i = table.schema.get_field_index(name)
            field = table.schema.field(i)
            table = table.set_column(i, field, pa.array([[v] for v in stat], type=field.type))
        pq.write_table(table, path)


def _check_mergeable(sources: list[str], roots: list[Path], metas: list[dict]) -> tuple[str, list[dict]]:
    """Refuse datasets lerobot cannot merge (fps, features in meta/info.json) or that ldt must not (video,
    env, renderer in meta/ldt.json); returns their one renderer and their info.json."""
    infos = [json.loads((root / "meta" / "info.json").read_text()) for root in roots]
    for src, info in zip(sources[1:], infos[1:]):
        if info["fps"] != infos[0]["fps"]:
            raise ContractError(f"{src}: fps {info['fps']} differs from {sources[0]}'s {infos[0]['fps']}")
        if info["features"] != infos[0]["features"]:
            only = sorted(set(info["features"]) ^ set(infos[0]["features"]))
            raise ContractError(f"{src}: features differ from {sources[0]}'s"
                                f"{' (only in one: ' + ', '.join(only) + ')' if only else ''}; "
                                "lerobot merges only datasets with identical features")
    for key in ("video", "env_id"):
        values = {json.dumps(m.get(key), sort_keys=True) for m in metas}
        if len(values) > 1:
            raise ContractError(f"the datasets were written with different {key!r} settings in {LDT_META}: "
                                f"{sorted(values)}")
    renderers = sorted({renderer_of_meta(m) for m in metas})
    if len(renderers) > 1:  # one dataset, one renderer's pixels (ldt.env.factory.Renderer)
        raise ContractError(f"the datasets were drawn by different renderers ({', '.join(renderers)}); "
                            "merge only datasets of one renderer")
    return renderers[0], infos


def _reused_seeds(sources: list[str], episodes: list[dict], all_seeds: np.ndarray, allow: bool) -> list[int]:
    """Env seeds used by more than one source's episodes (the same track twice): refused unless `allow`."""
    values, counts = np.unique(all_seeds, return_counts=True)
    reused = sorted(int(v) for v in values[counts > 1])
    if reused and not allow:
        owners = [src for src, e in zip(sources, episodes) if reused[0] in e["seed"]]
        raise ContractError(f"{len(reused)} env seeds are used by episodes of more than one dataset (e.g. seed "
                            f"{reused[0]} in {', '.join(owners)}): the same track twice; collect with another "
                            "--seed, or pass --allow-reused-seeds to merge anyway")
    return reused


def merge_datasets(sources: list[str], out: str | Path, repo_id: str | None = None,
                   allow_reused_seeds: bool = False) -> dict:
    """Merge raw ldt datasets into `out` with one policy table; returns a summary."""
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_tools import recompute_stats

    if len(sources) < 2:
        raise UsageError(f"merge needs at least 2 datasets, got {len(sources)}")
    out = Path(out)
    resolved = [_resolve(s) for s in sources]
    roots = [Path(r.root) for r in resolved]
    if len({r.resolve() for r in roots}) != len(roots):
        raise UsageError("the same dataset is given twice")
    metas = []
    for src, r in zip(sources, resolved):
        if _kind(Path(r.root)) == "latent":
            raise ContractError(f"{src}: a latent dataset; merge the raw datasets, then `ldt encode` the result")
        metas.append(check_ldt_dataset(r.root, "raw", src))
    renderer, infos = _check_mergeable(sources, roots, metas)
    policies, maps = unify_policies([m["policies"] for m in metas])
    episodes = [_episodes(root) for root in roots]
    all_seeds = np.concatenate([e["seed"] for e in episodes])
    reused = _reused_seeds(sources, episodes, all_seeds, allow_reused_seeds)
    repo_id = repo_id or f"local/{out.name}"
    refuse_existing(out)
    _quiet()
    # written beside --out and swapped in whole at the end (ldt.core.runs): a kill never leaves half a dataset
    with atomic_dir(out, create=False) as staging:
        with quiet_lerobot_bars():
            aggregate_datasets(repo_ids=[f"local/{root.name}" for root in roots], aggr_repo_id=repo_id,
                               roots=roots, aggr_root=staging)
        # aggregate_datasets appends the sources' episodes in order: source k's episode e is offset_k + e
        new_policy = np.concatenate([np.asarray(m, np.int64)[e["policy_index"]] for m, e in zip(maps, episodes)])
        merged = _episodes(staging)
        if not (np.array_equal(merged["episode_index"], np.arange(len(new_policy)))
                and np.array_equal(merged["seed"], all_seeds)):
            raise RuntimeError("aggregate_datasets did not append the sources' episodes in order")
        _rewrite_policy_index(staging, new_policy)
        recompute_stats(_open(None, staging))
        meta = {
            **base_meta("raw", renderer=renderer),  # the sources' one renderer
            "repo_id": repo_id,
            "policies": policies,
            "collection": {"seed": [m.get("collection", {}).get("seed") for m in metas],
                           "episodes": int(len(new_policy)),
                           "max_steps": _common([m.get("collection", {}).get("max_steps") for m in metas])},
            "video": metas[0].get("video"),
            "merged_from": [{"repo_id": r.repo_id if not r.local else str(r.root), "revision": r.revision,
                             "local": r.local, "content_hash": dataset_hash(root),
                             "episodes": int(len(e["seed"])), "policy_index_map": m}
                            for r, root, e, m in zip(resolved, roots, episodes, maps)],
        }
        if reused:
            meta["reused_seeds"] = reused
        write_ldt_meta(staging, meta)
        _write_card(staging, repo_id, meta)
        check_ldt_dataset(staging, "raw")
        write_marker(staging, "merge")  # ldt.core.runs: the folder says which verb made it
    return {"episodes": int(len(new_policy)), "frames": int(sum(i["total_frames"] for i in infos)),
            "policies": policies, "reused_seeds": reused}


def _common(values: list):
    return values[0] if len({json.dumps(v) for v in values}) == 1 else values


# ---------------------------------------------------------------- split


def _episode_list(text: str, flag: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise UsageError(f"{flag}: {part!r} is not an episode index or range (e.g. 0-9,12)")
        lo, hi = int(m[1]), int(m[2] or m[1])
        if hi < lo:
            raise UsageError(f"{flag}: empty range {part!r}")
        out.extend(range(lo, hi + 1))
    return out


def parse_splits(items: list[str]) -> dict[str, float | list[int]]:
    """`--split NAME=0.8` (a share of the episodes) or `--split NAME=0-9,12` (episode indices)."""
    splits: dict[str, float | list[int]] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        flag = f"--split {item}"
        if not sep or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise UsageError(f"{flag}: expected NAME=FRACTION or NAME=EPISODES, NAME of letters, digits, _ . -")
        if name in splits:
            raise UsageError(f"{flag}: split {name!r} given twice")
        if "." in spec:  # a fraction is written with a point (0.8, 1.0): "1" is episode 1
            try:
                splits[name] = float(spec)
            except ValueError:
                raise UsageError(f"{flag}: {spec!r} is not a fraction (e.g. 0.8)") from None
            if not 0.0 < splits[name] <= 1.0:
                raise UsageError(f"{flag}: a fraction must be in (0, 1], got {spec}")
        else:
            splits[name] = _episode_list(spec, flag)
    kinds = {isinstance(v, float) for v in splits.values()}
    if len(kinds) > 1:
        raise UsageError("--split: give all splits as fractions or all as episode lists, not a mix")
    return splits


def episode_splits(splits: dict[str, float | list[int]], n: int) -> dict[str, list[int]]:
    """Fractions become consecutive runs of episodes in order (the first split from episode 0)."""
    if all(isinstance(v, float) for v in splits.values()):
        total = sum(splits.values())
        if total > 1.0 + 1e-9:
            raise UsageError(f"--split fractions sum to {total:g} > 1")
        out, start = {}, 0
        for name, frac in splits.items():
            k = int(round(frac * n))
            out[name] = list(range(start, min(start + k, n)))
            start += k
        splits = out
    seen: set[int] = set()
    for name, eps in splits.items():
        if not eps:
            raise UsageError(f"--split {name}: no episodes (the dataset has {n})")
        bad = sorted(e for e in eps if not 0 <= e < n)
        if bad:
            raise UsageError(f"--split {name}: episodes {bad[:5]} do not exist (the dataset has {n}: 0-{n - 1})")
        if seen & set(eps):
            raise UsageError(f"--split {name}: episodes {sorted(seen & set(eps))[:5]} are in another split too")
        seen |= set(eps)
    return {name: sorted(set(eps)) for name, eps in splits.items()}


def split_dataset(source: str, out: str | Path, splits: dict[str, float | list[int]],
                  repo_id: str | None = None) -> dict[str, list[int]]:
    """Split an ldt dataset into `out/NAME` datasets; returns each split's source episode indices."""
    from lerobot.datasets import dataset_tools

    out = Path(out)
    resolved = _resolve(source)
    root = Path(resolved.root)
    kind = _kind(root)
    meta = check_ldt_dataset(root, kind, source)
    n = json.loads((root / "meta" / "info.json").read_text())["total_episodes"]
    plan = episode_splits(splits, n)
    prefix = repo_id or f"local/{out.name}"
    refuse_existing(out)
    _quiet()
    # written beside --out and swapped in whole at the end (ldt.core.runs): a kill never leaves half a dataset
    with atomic_dir(out, create=False) as staging:
        with quiet_lerobot_bars():
            dataset_tools.split_dataset(_open(resolved), splits=plan, output_dir=staging)
        of = {"repo_id": resolved.repo_id if not resolved.local else str(root), "revision": resolved.revision,
              "local": resolved.local, "content_hash": dataset_hash(root)}
        for name, eps in plan.items():
            part = staging / name
            split_meta = {**meta, "repo_id": f"{prefix}-{name}",
                          "split": {"of": of, "name": name, "episodes": eps}}
            if isinstance(meta.get("seeds"), list) and len(meta["seeds"]) == n:
                split_meta["seeds"] = [meta["seeds"][e] for e in eps]
            write_ldt_meta(part, split_meta)
            _write_card(part, split_meta["repo_id"], split_meta)
            check_ldt_dataset(part, kind)
        write_marker(staging, "split")  # ldt.core.runs: the folder says which verb made it
    return plan
