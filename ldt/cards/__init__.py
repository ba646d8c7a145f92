"""Every card ldt writes: dataset cards and model cards, Hub metadata through huggingface_hub's card data classes.

The body of a card is a template in `ldt/cards/templates/` (package data) (string.Template `$fields`); its YAML metadata is a
`DatasetCardData` / `ModelCardData` built here, so the Hub's fields (license, task / pipeline tags, tags,
base model, datasets, model-index) are filled in one place for every artefact. Nothing here imports a stage.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from string import Template

import numpy as np

LICENSE = "apache-2.0"
ENV_ID = "CarRacing-v3"
DATA_FILES = [{"config_name": "default", "data_files": "data/*/*.parquet"}]


# --------------------------------------------------------------------------------------------------
# shared pieces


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


def episode_summary(root: Path) -> list[dict]:
    """Per episode: index, seed, policy_index, frames, return (from return_to_go at its first frame)."""
    from ldt.contracts import read_columns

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
    """Episodes, frames and return mean ± std per behaviour policy (the card's table)."""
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


def policy_table(rows: list[dict]) -> str:
    """The markdown rows of `policy_rows` (header in the templates): index, spec, episodes, frames, return."""
    return "\n".join(f"| {r['index']} | `{r['spec']}` | {r['episodes']} | {r['frames']} | "
                     f"{r['mean']:.1f} ± {r['std']:.1f} |" for r in rows) or "| – | – | 0 | 0 | – |"


def _with_yaml(data, body: str, first: tuple[str, ...] = ()) -> str:
    return f"---\n{data.to_yaml(original_order=list(first))}\n---\n\n{body.lstrip()}"


def hub_id(record: dict | None) -> str | None:
    """The Hub id of an input record, or None for a local one (a local path is no Hub metadata)."""
    from ldt.hub.ids import is_repo_id

    if not isinstance(record, dict):
        return None
    repo_id = str(record.get("repo_id") or "")
    if record.get("local") or not is_repo_id(repo_id) or Path(repo_id).exists():
        return None
    if "revision" in record and not record["revision"]:
        return None
    return repo_id


# --------------------------------------------------------------------------------------------------
# dataset cards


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
        ldt_version=meta["ldt_version"], policy_table=policy_table(policy_rows(summary, meta["policies"])),
        seed=meta["collection"]["seed"], max_steps=meta["collection"]["max_steps"] or "env limit (1000)",
        video=", ".join(f"{k}={v}" for k, v in meta["video"].items()),
    )
    text = _with_yaml(_dataset_data(frames, ["offline-rl", "decision-transformer"]), body)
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
        policy_rows=policy_table(policy_rows(episode_summary(root), meta.get("policies", []))),
    )
    data = _dataset_data(frames, ["latent", "offline-rl"])
    sources = [i for i in (hub_id(source),) if i]
    if sources:
        data.source_datasets = sources
    (root / "README.md").write_text(_with_yaml(data, body))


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


# --------------------------------------------------------------------------------------------------
# model cards


def _is_policy(config: dict) -> bool:
    from ldt.models import MODEL_TYPES

    return config.get("model_type") in MODEL_TYPES or config.get("algo") in ("ppo", "ppo-lstm")


def eval_of(folder: Path, config: dict) -> dict | None:
    """The evaluation to publish: `ldt eval`'s result recorded in the folder, or the trainer's own."""
    for name in ("eval.json", "eval_results.json"):
        path = Path(folder) / name
        if path.is_file():
            try:
                result = json.loads(path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
            if isinstance(result, dict) and "mean" in result:
                return result
    ev = config.get("eval")
    return ev if isinstance(ev, dict) and "mean" in ev else None


def fill_model_card_data(data, config: dict, name: str, eval_result: dict | None = None):
    """The Hub's fields of a model card from a checkpoint's config.json: license, pipeline tag, tags, base model
    (the encoder), datasets (latent + raw, or the VAE's raw), and a model-index when an evaluation exists.
    Fields already set (by the trainer's own card) are kept; only Hub ids are written, never local paths."""
    from huggingface_hub import EvalResult

    data.library_name = data.get("library_name") or "ldt"
    data.license = data.get("license") or LICENSE
    model_type = str(config.get("model_type") or config.get("algo") or "")
    tags = list(data.get("tags") or [])
    extra = ["ldt", "carracing", model_type]
    if _is_policy(config):
        data.pipeline_tag = data.get("pipeline_tag") or "reinforcement-learning"
        extra += ["reinforcement-learning", "offline-rl" if config.get("encoder") else "deep-rl"]
    data.tags = tags + [t for t in dict.fromkeys(extra) if t and t not in tags]
    encoder = hub_id(config.get("encoder"))
    if encoder:
        data.base_model = encoder
    dataset = config.get("dataset") if isinstance(config.get("dataset"), dict) else {}
    datasets = [i for i in (hub_id(dataset), hub_id(dataset.get("source"))) if i]
    if datasets:
        data.datasets = list(dict.fromkeys([*datasets, *(data.get("datasets") or [])]))
    elif data.get("datasets"):
        data.datasets = [d for d in data.datasets if hub_id({"repo_id": d})]  # drop local paths
    if eval_result is not None and "mean" in eval_result:
        data.model_name = data.get("model_name") or name.split("/")[-1]
        # how it was measured travels with the number: episodes, and a step cap when episodes were cut short
        episodes = eval_result.get("episodes", len(eval_result.get("returns") or []))
        cap = eval_result.get("max_steps")
        data.eval_results = [EvalResult(
            task_type="reinforcement-learning", task_name="reinforcement-learning",
            dataset_type=ENV_ID, dataset_name=ENV_ID, dataset_config=f"max_steps={cap}" if cap else None,
            metric_type="mean_reward", metric_name=f"mean_reward over {episodes} episodes" if episodes
            else "mean_reward", metric_value=f"{eval_result['mean']:.2f} +/- {eval_result.get('std', 0.0):.2f}")]
    return data


def _load_card(folder: Path, text: str | None = None):
    from huggingface_hub import ModelCard

    readme = Path(folder) / "README.md"
    if text is not None:
        return ModelCard(text)
    if readme.is_file():
        return ModelCard.load(readme)
    return None


def _default_card_text(folder: Path, config: dict, name: str) -> str:
    kind = config.get("model_type") or config.get("algo") or ("sb3" if any(Path(folder).glob("*.zip"))
                                                              else "checkpoint")
    return "---\n---\n\n" + render("model_card.md", name=name, kind=kind)


def model_card_text(folder: Path, config: dict, name: str, text: str | None = None,
                    eval_result: dict | None = None) -> str:
    """The card of a checkpoint folder: its trainer's card (or `text`, or the default template) with the Hub's
    fields filled from `config` and the evaluation (`eval_result`, else `eval_of(folder)`)."""
    card = _load_card(folder, text)
    if card is None:
        card = _load_card(folder, _default_card_text(folder, config, name))
    ev = eval_result if eval_result is not None else eval_of(folder, config)
    data = fill_model_card_data(card.data, config, name, ev)
    body = card.text
    if _is_latent_policy(config):
        # re-rendered every time: a Hub id once pushed; a local folder's name says nothing to a reader
        body = _without_section(body, USAGE_HEADING).rstrip("\n") + "\n" + render(
            "policy_usage.md", name=name if "/" in name else "ID_OR_DIR")
    return _with_yaml(data, body, first=("library_name",))


USAGE_HEADING = "## Use it from Python"


def _without_section(body: str, heading: str) -> str:
    """`body` without the markdown section that starts at `heading` (up to the next `## ` heading)."""
    start = body.find("\n" + heading)
    if start < 0:
        return body
    end = body.find("\n## ", start + 1 + len(heading))
    return body[:start] + (body[end:] if end >= 0 else "\n")


def _is_latent_policy(config: dict) -> bool:
    """Checkpoints of the offline-model registry (dt, bc, peers, ...) get the Python API loop in their card."""
    from ldt.models import model_types

    return config.get("model_type") in model_types()


def save_model_card(folder: Path, text: str, config: dict) -> None:
    """Write a trainer's card `text` as README.md, with the Hub's fields filled (trainers call this)."""
    (Path(folder) / "README.md").write_text(model_card_text(folder, config, Path(folder).name, text=text))


def model_card_for_push(root: Path, repo_id: str) -> bytes:
    """README.md as pushed: the folder's card, with the Hub fields from its (already re-pointed) config.json."""
    config_path = Path(root) / "config.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else {}
    return model_card_text(root, config, repo_id).encode()


def record_eval(folder: Path, result: dict) -> None:
    """Write an `ldt eval` result into a checkpoint folder's card (model-index), keeping the rest of it."""
    folder = Path(folder)
    config_path = folder / "config.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else {}
    text = model_card_text(folder, config, folder.name, eval_result=result)
    from ldt.runs import atomic_write_text

    atomic_write_text(folder / "README.md", text)


def record_eval_in_checkpoint(spec: str, result: dict) -> Path | None:
    """`ldt eval --policy DIR` (or `ppo:DIR`): the result goes into DIR's card; a Hub id or scripted spec is left."""
    scheme, sep, rest = spec.partition(":")
    folder = Path(rest if sep and scheme in ("ppo", "ppo-lstm") else spec)
    if not (folder / "config.json").is_file():
        return None
    try:
        record_eval(folder, result)
    except OSError as err:  # a read-only folder: the evaluation itself is done and printed
        import logging

        logging.getLogger("ldt").warning("could not record the evaluation in %s/README.md: %s", folder, err)
        return None
    return folder


__all__ = ["render", "size_category", "episode_summary", "policy_rows", "policy_table", "write_raw_card",
           "write_latent_card", "lerobot_card_kwargs", "fill_model_card_data", "model_card_text", "save_model_card",
           "model_card_for_push", "record_eval", "record_eval_in_checkpoint", "eval_of", "hub_id"]
