"""Every card ldt writes, one module per kind of artefact; Hub metadata through huggingface_hub's card data.

`common` (the shared pieces: `render` of the templates in `templates/`, package data read with
importlib.resources; YAML front matter; Hub ids), `datasets` (raw and latent dataset cards), `checkpoints` (a
checkpoint's card with the Hub's fields filled, told its kind or reading it from the checkpoint's config,
never from the model registry), `vae` (the VAE-GAN's card and its probe table), `ppo` (an online behaviour
policy's). Nothing here imports a verb.
"""

from ldt.cards.checkpoints import (KINDS, card_kind, eval_of, fill_model_card_data, model_card_for_push,
                                   model_card_text, record_eval, record_eval_in_checkpoint, save_model_card)
from ldt.cards.datasets import (episode_summary, lerobot_card_kwargs, policy_markdown, policy_rows,
                                write_latent_card, write_raw_card)
from ldt.cards.common import hub_id, render, size_category

__all__ = ["KINDS", "card_kind", "render", "size_category", "episode_summary", "policy_rows", "policy_markdown",
           "write_raw_card", "write_latent_card", "lerobot_card_kwargs", "fill_model_card_data", "model_card_text",
           "save_model_card", "model_card_for_push", "record_eval", "record_eval_in_checkpoint", "eval_of", "hub_id"]
