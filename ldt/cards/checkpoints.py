"""Checkpoint (model) cards: a trainer's card with the Hub's fields filled, rewritten on push and on `ldt eval`.

What kind of checkpoint a card is for decides its tags and sections; the writer is told the kind (`KINDS`) or
reads it from the checkpoint's own config.json (`card_kind`), never from the model registry: an offline
policy records the encoder it reads latents of, an online one the SB3 algorithm.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from ldt.core.atomic import atomic_write_text
from ldt.cards.common import ENV_ID, LICENSE, hub_id, render, with_yaml

# latent-policy: an offline policy over an encoder's latents (dt, bc, reinformer, the d3rlpy peers, ...);
# online-policy: an SB3 policy on the env's frames (ppo, ppo-lstm); encoder: a VAE-GAN or other encoder;
# checkpoint: anything else ldt writes a card for
KINDS = ("latent-policy", "online-policy", "encoder", "checkpoint")
USAGE_HEADING = "## Use it from Python"


def card_kind(config: dict) -> str:
    """The kind of checkpoint a config.json describes, from its own fields."""
    if config.get("algo") in ("ppo", "ppo-lstm"):
        return "online-policy"
    if config.get("model_type") == "world-model":  # reads latents too, but acts on nothing: a plain checkpoint
        return "checkpoint"
    if config.get("model_type") and "encoder" in config:
        return "latent-policy"
    if config.get("model_type") == "vaegan":
        return "encoder"
    return "checkpoint"


def _kind(config: dict, kind: str | None) -> str:
    if kind is None:
        return card_kind(config)
    if kind not in KINDS:
        raise ValueError(f"unknown card kind {kind!r}; choose from {', '.join(KINDS)}")  # a caller's bug
    return kind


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


def _eval_results(eval_result: dict) -> list:
    from huggingface_hub import EvalResult

    # how it was measured travels with the number: episodes, and a step cap when episodes were cut short
    episodes = eval_result.get("episodes", len(eval_result.get("returns") or []))
    cap = eval_result.get("max_steps")
    return [EvalResult(
        task_type="reinforcement-learning", task_name="reinforcement-learning",
        dataset_type=ENV_ID, dataset_name=ENV_ID, dataset_config=f"max_steps={cap}" if cap else None,
        metric_type="mean_reward", metric_name=f"mean_reward over {episodes} episodes" if episodes
        else "mean_reward", metric_value=f"{eval_result['mean']:.2f} +/- {eval_result.get('std', 0.0):.2f}")]


def fill_model_card_data(data, config: dict, name: str, eval_result: dict | None = None, kind: str | None = None):
    """The Hub's fields of a model card from a checkpoint's config.json: license, pipeline tag, tags, base model
    (the encoder), datasets (latent + raw, or the VAE's raw), and a model-index when an evaluation exists.
    Fields already set (by the trainer's own card) are kept; only Hub ids are written, never local paths."""
    kind = _kind(config, kind)
    data.library_name = data.get("library_name") or "ldt"
    data.license = data.get("license") or LICENSE
    model_type = str(config.get("model_type") or config.get("algo") or "")
    tags = list(data.get("tags") or [])
    extra = ["ldt", "carracing", model_type]
    if kind in ("latent-policy", "online-policy"):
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
        data.eval_results = _eval_results(eval_result)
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


def _without_section(body: str, heading: str) -> str:
    """`body` without the markdown section that starts at `heading` (up to the next `## ` heading)."""
    start = body.find("\n" + heading)
    if start < 0:
        return body
    end = body.find("\n## ", start + 1 + len(heading))
    return body[:start] + (body[end:] if end >= 0 else "\n")


def model_card_text(folder: Path, config: dict, name: str, text: str | None = None,
                    eval_result: dict | None = None, kind: str | None = None) -> str:
    """The card of a checkpoint folder: its trainer's card (or `text`, or the default template) with the Hub's
    fields filled from `config` and the evaluation (`eval_result`, else `eval_of(folder)`)."""
    kind = _kind(config, kind)
    card = _load_card(folder, text)
    if card is None:
        card = _load_card(folder, _default_card_text(folder, config, name))
    ev = eval_result if eval_result is not None else eval_of(folder, config)
    data = fill_model_card_data(card.data, config, name, ev, kind=kind)
    body = card.text
    if kind == "latent-policy":
        # re-rendered every time: a Hub id once pushed; a local folder's name says nothing to a reader
        body = _without_section(body, USAGE_HEADING).rstrip("\n") + "\n" + render(
            "policy_usage.md", name=name if "/" in name else "ID_OR_DIR")
    return with_yaml(data, body, first=("library_name",))


def save_model_card(folder: Path, text: str, config: dict, kind: str | None = None) -> None:
    """Write a trainer's card `text` as README.md, with the Hub's fields filled (trainers call this).
    `kind` (one of KINDS) is what the trainer wrote; without it, read from `config` (`card_kind`)."""
    (Path(folder) / "README.md").write_text(model_card_text(folder, config, Path(folder).name, text=text,
                                                            kind=kind))


def _folder_config(root: Path) -> dict:
    config_path = Path(root) / "config.json"
    return json.loads(config_path.read_text()) if config_path.is_file() else {}


def model_card_for_push(root: Path, repo_id: str) -> bytes:
    """README.md as pushed: the folder's card, with the Hub fields from its (already re-pointed) config.json."""
    return model_card_text(root, _folder_config(root), repo_id).encode()


def record_eval(folder: Path, result: dict) -> None:
    """Write an `ldt eval` result into a checkpoint folder's card (model-index), keeping the rest of it."""
    folder = Path(folder)
    text = model_card_text(folder, _folder_config(folder), folder.name, eval_result=result)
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
        logging.getLogger("ldt").warning("could not record the evaluation in %s/README.md: %s", folder, err)
        return None
    return folder


__all__ = ["KINDS", "USAGE_HEADING", "card_kind", "eval_of", "fill_model_card_data", "model_card_text",
           "save_model_card", "model_card_for_push", "record_eval", "record_eval_in_checkpoint"]
