"""ldt: offline driving policies with a Decision Transformer in the latent space of a VAE-GAN."""

import gymnasium as gym

from ldt.version import __version__  # noqa: F401  (one definition; pyproject.toml reads it too)

# `import ldt` registers its two CarRacing-v3 renderers: `exact`, pixel-identical to gymnasium's
# (ldt/env/exact_renderer.py), and `fast`, drawn at the observation's resolution (ldt/env/lowres_renderer.py).
for _id, _entry in (("ldt/CarRacing-v3", "ldt.env.exact_renderer:ExactCarRacing"),
                    ("ldt/CarRacingLowRes-v3", "ldt.env.lowres_renderer:LowResCarRacing")):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry, max_episode_steps=1000, reward_threshold=900)


def __getattr__(name: str):
    # `ldt.load_policy` imports torch and the models only when first used: `import ldt` stays light
    if name in ("load_policy", "Policy"):
        from ldt import api

        return getattr(api, name)
    raise AttributeError(f"module 'ldt' has no attribute {name!r}")
