"""Dataset cards: README.md of a raw dataset (`ldt collect`, `merge`, `split`) and of a latent one (`ldt encode`).

The body is a template (templates/raw_dataset_card.md, templates/latent_dataset_card.md); the YAML is
huggingface_hub's DatasetCardData. The per-policy table is computed from the dataset's own columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ldt.cards.common import DATA_FILES, LICENSE, hub_id, render, size_category, with_yaml
from ldt.data.contracts import read_columns


def episode_summary(root: Path) -> list[dict]:
    """Per episode: index, seed, policy_index, frames, return (from return_to_go at its first frame)."""
    cols = read_columns(root, ["episode_index", "frame_index", "seed", "policy_index", "return_to_go"])
    first = cols["frame_index"] == 0
    counts = np.bincount(cols["episode_index"]) if len(cols["episode_index"]) else np.zeros(0, int)
    return [
        {"episode_index": int(e), "seed": int(s), "policy_index": int(p), "frames": int(counts[e]),
         "return": float(r)}
        for e, s, p, r in zip(cols["episode_index"][first], cols["seed"][first],
                              cols["policy_index"][first], cols["return_to_go"][first])
    ]


def policy_rows(summary: list[dict], policies: list[dict]) -> list[dict]:
    """Episodes, frames and return mean ± std per behaviour policy (the card's table, as rows)."""
    rows = []
    for i, p in enumerate(policies):
        index = int(p.get("index", i))
        eps = [e for e in summary if e["policy_index"] == index]
        rets = np.array([e["return"] for e in eps], dtype=np.float64)
        rows.append({"index": index, "spec": p.get("spec", "?"), "episodes": len(eps),
                     "frames": int(sum(e["frames"] for e in eps)),
                     "mean": float(rets.mean()) if len(rets) else float("nan"),
                     "std": float(rets.std()) if len(rets) else float("nan")})
    return rows


def policy_markdown(rows: list[dict]) -> str:
    """The markdown rows of `policy_rows` (header in the templates): index, spec, episodes, frames, return."""
    return "\n".join(f"| {r['index']} | `{r['spec']}` | {r['episodes']} | {r['frames']} | "
                     + (f"{r['mean']:.1f} ± {r['std']:.1f} |" if r["episodes"] else "– |")
                     for r in rows) or "| – | – | 0 | 0 | – |"


def _dataset_data(frames: int, tags: list[str]):
    from huggingface_hub import DatasetCardData

    return DatasetCardData(license=LICENSE, task_categories=["robotics", "reinforcement-learning"],
                           tags=["LeRobot", "ldt", "carracing", *tags], size_categories=[size_category(frames)],
                           configs=DATA_FILES)


def write_raw_card(root: Path, repo_id: str, meta: dict, summary: list[dict]) -> None:
    """README.md of a raw dataset written by `ldt collect`."""
    frames = sum(e["frames"] for e in summary)
    body = render(
        "raw_dataset_card.md",
        repo_id=repo_id, episodes=len(summary), frames=frames,
        env_id=meta["env_id"], gymnasium_version=meta["gymnasium_version"], fps=meta["fps"],
        ldt_version=meta["ldt_version"], policy_table=policy_markdown(policy_rows(summary, meta["policies"])),
        seed=meta["collection"]["seed"], max_steps=meta["collection"]["max_steps"] or "env limit (1000)",
        video=", ".join(f"{k}={v}" for k, v in meta["video"].items()),
    )
    text = with_yaml(_dataset_data(frames, ["offline-rl", "decision-transformer"]), body)
    (root / "README.md").write_text(text)


def write_latent_card(root: Path, repo_id: str, meta: dict, episodes: int, frames: int) -> None:
    """README.md of a latent dataset written by `ldt encode`."""
    t = meta["transform"]
    shape = "×".join(str(s) for s in meta.get("latent_shape") or [meta["latent_dim"]])
    source, encoder = meta["source"], meta["encoder"]
    body = render(
        "latent_dataset_card.md",
        repo_id=repo_id, source_repo_id=source["repo_id"], source_revision=source.get("revision") or "local folder",
        source_hash=source.get("content_hash") or source.get("hash"), encoder_repo_id=encoder["repo_id"],
        encoder_hash=encoder["hash"], latent_dim=meta["latent_dim"], latent_shape=shape,
        transform=f"{t['size']}×{t['size']} {'grayscale' if t['grayscale'] else 'RGB'}",
        episodes=episodes, frames=frames, fps=meta["fps"], env_id=meta["env_id"], ldt_version=meta["ldt_version"],
        policy_rows=policy_markdown(policy_rows(episode_summary(root), meta.get("policies", []))),
    )
    data = _dataset_data(frames, ["latent", "offline-rl"])
    sources = [i for i in (hub_id(source),) if i]
    if sources:
        data.source_datasets = sources
    (root / "README.md").write_text(with_yaml(data, body))


def write_imported_card(root: Path, repo_id: str, meta: dict) -> None:
    """README.md of a dataset `ldt import` made: where it came from and which columns ldt filled in."""
    imported, summary = meta["imported"], episode_summary(root)
    source = imported["source"]
    frames = sum(e["frames"] for e in summary)
    body = render(
        "imported_dataset_card.md",
        repo_id=repo_id, episodes=len(summary), frames=frames, fps=meta["fps"], ldt_version=meta["ldt_version"],
        source_repo_id=source["repo_id"], source_revision=source.get("revision") or "local folder",
        source_hash=source.get("content_hash"), image_key=imported["image_key"],
        filled_rows="\n".join(f"| `{k}` | {v} |" for k, v in imported["filled"].items()) or "| – | none |",
        policy_rows=policy_markdown(policy_rows(summary, meta["policies"])),
    )
    data = _dataset_data(frames, ["offline-rl", "imported"])
    if hub_id(source):
        data.source_datasets = [hub_id(source)]
    (root / "README.md").write_text(with_yaml(data, body))


def write_imagined_card(root: Path, repo_id: str, meta: dict, info: dict) -> None:
    """README.md of an `ldt imagine` dataset: it says first that the frames are a world model's, not the env's."""
    rec, source = meta["imagined"], meta["source"]
    policies = "\n".join(f"| {p['index']} | `{p['spec']}` |" for p in meta["policies"])
    body = f"""# {repo_id}: imagined data (not real episodes)

**{info['imagined_frames']} of its {info['frames']} frames were dreamt by a world model**, not played in
CarRacing: each of its {info['episodes']} episodes is a real prefix of an episode of
`{source['repo_id']}` (revision {source.get('revision') or 'local folder'}), then the continuation a policy drove
in the dream of `{rec['world_model']['repo_id']}`. The `imagined` column says which frames are which and
`uncertainty` gives the world model's ensemble disagreement at each (0 on real frames); `return_to_go` runs over
real and predicted rewards alike. Written by `ldt imagine` (ldt {meta['ldt_version']}); train on it only beside
real data (`ldt train --dataset REAL --imagined THIS`).

| | |
|---|---|
| dreams tried / kept | {rec['tried']} / {rec['kept']} |
| filter | {'pessimistic return above the real continuation, pessimism ' + str(rec['pessimism']) if rec['filter'] else 'none (every dream kept)'} |
| uncertainty stop | {'on' if rec['uncertainty_stop'] else 'off'} |
| horizon, action noise | {rec['horizon']} steps, {rec['noise']} |

| policy_index | dreaming policy |
|---|---|
{policies}
"""
    data = _dataset_data(info["frames"], ["latent", "imagined", "synthetic", "world-model"])
    if hub_id(source):
        data.source_datasets = [hub_id(source)]
    (root / "README.md").write_text(with_yaml(data, body))


def write_relabelled_card(root: Path, source_card: Path, repo_id: str, meta: dict, mean_return: float,
                          mean_relabelled: float) -> None:
    """README.md of `ldt relabel`'s derivative: the source card (dataset_tools drops it) plus a section on the
    relabelled column, with the mean episode return before and after."""
    text = source_card.read_text() if source_card.exists() else f"# {repo_id}\n"
    column, parent = meta["relabel"]["column"], meta["parent"]["repo_id"]
    text = text.rstrip() + f"""

## Relabelled return-to-go (`{column}`)

Derived from `{parent}` by `ldt relabel` (QDT-style, Yamagata et al. 2023):
`{meta['relabel']['formula']}`, with V an expectile value of the latents
(`meta/ldt.json` → `relabel.value`). Mean episode return {mean_return:.1f}
(`return_to_go`) → {mean_relabelled:.1f} (`{column}`).
Train on it with `ldt train dt --rtg-column {column}`.
"""
    (root / "README.md").write_text(text)


def lerobot_card_kwargs(root: Path) -> dict:
    """Tags, license and body of ldt's own dataset card, for the card lerobot's `push_to_hub` generates."""
    readme = root / "README.md"
    if not readme.is_file():
        return {"tags": ["ldt", "carracing"], "license": LICENSE}
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(readme)
    tags = [t for t in (card.data.get("tags") or []) if t != "LeRobot"]  # lerobot adds its own
    for tag in ("ldt", "carracing"):
        if tag not in tags:
            tags.append(tag)
    return {"tags": tags, "license": card.data.get("license") or LICENSE,
            "dataset_description": card.text.strip()}


__all__ = ["episode_summary", "policy_rows", "policy_markdown", "write_raw_card", "write_latent_card",
           "write_relabelled_card", "lerobot_card_kwargs"]
