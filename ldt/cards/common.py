"""The pieces every card shares: templates (package data), the Hub's size bucket, YAML front matter, Hub ids."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from string import Template

from ldt.hub.ids import is_repo_id

LICENSE = "apache-2.0"
ENV_ID = "CarRacing-v3"
DATA_FILES = [{"config_name": "default", "data_files": "data/*/*.parquet"}]


def render(template: str, **fields) -> str:
    """The body of `templates/<template>` with its `$fields` filled (a missing field is a KeyError: a bug).

    The templates are package data, read through importlib.resources: an installed wheel has them as well as
    an editable checkout."""
    path = resources.files("ldt.cards").joinpath("templates", template)
    if not path.is_file():
        raise FileNotFoundError(f"card template {template} is missing from the ldt package (ldt/cards/templates)")
    return Template(path.read_text(encoding="utf-8")).substitute(**fields)


def size_category(frames: int) -> str:
    """The Hub's size_categories bucket for a number of rows."""
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                        (1_000_000, "100K<n<1M"), (10_000_000, "1M<n<10M")):
        if frames < limit:
            return name
    return "10M<n<100M"


def with_yaml(data, body: str, first: tuple[str, ...] = ()) -> str:
    """A card's text: `data` (a huggingface_hub CardData) as YAML front matter, then the markdown body."""
    return f"---\n{data.to_yaml(original_order=list(first))}\n---\n\n{body.lstrip()}"


def hub_id(record: dict | None) -> str | None:
    """The Hub id of an input record, or None for a local one (a local path is no Hub metadata)."""
    if not isinstance(record, dict):
        return None
    repo_id = str(record.get("repo_id") or "")
    if record.get("local") or not is_repo_id(repo_id) or Path(repo_id).exists():
        return None
    if "revision" in record and not record["revision"]:
        return None
    return repo_id


__all__ = ["LICENSE", "ENV_ID", "DATA_FILES", "render", "size_category", "with_yaml", "hub_id"]
