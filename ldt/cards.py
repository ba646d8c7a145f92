"""Dataset cards: fill the templates in `datasets_cards/` with a dataset's facts."""

from __future__ import annotations

from pathlib import Path
from string import Template

CARDS_DIR = Path(__file__).resolve().parent.parent / "datasets_cards"


def render(template: str, **fields) -> str:
    path = CARDS_DIR / template
    if not path.exists():
        raise FileNotFoundError(f"dataset card template {path} is missing")
    return Template(path.read_text()).substitute(**fields)


def size_category(frames: int) -> str:
    """The Hub's size_categories bucket for a number of rows."""
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                        (1_000_000, "100K<n<1M"), (10_000_000, "1M<n<10M")):
        if frames < limit:
            return name
    return "10M<n<100M"


def write_raw_card(root: Path, repo_id: str, meta: dict, summary: list[dict]) -> None:
    from ldt.collect import policy_table

    rows = policy_table(summary, meta["policies"])
    table = "\n".join(f"| {r['index']} | `{r['spec']}` | {r['episodes']} | {r['frames']} | "
                      f"{r['mean']:.1f} ± {r['std']:.1f} |" for r in rows)
    frames = sum(e["frames"] for e in summary)
    text = render(
        "raw_dataset_card.md",
        repo_id=repo_id, episodes=len(summary), frames=frames, size_category=size_category(frames),
        env_id=meta["env_id"], gymnasium_version=meta["gymnasium_version"], fps=meta["fps"],
        ldt_version=meta["ldt_version"], policy_table=table, seed=meta["collection"]["seed"],
        max_steps=meta["collection"]["max_steps"] or "env limit (1000)",
        video=", ".join(f"{k}={v}" for k, v in meta["video"].items()),
    )
    (root / "README.md").write_text(text)
