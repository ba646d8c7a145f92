"""ldt: offline driving policies with a Decision Transformer in the latent space of a VAE-GAN."""

import gymnasium as gym

__version__ = "0.1.0"

# `import ldt` registers the pixel-identical fast CarRacing (see ldt/fast_carracing.py).
if "ldt/CarRacing-v3" not in gym.registry:
    gym.register(
        id="ldt/CarRacing-v3",
        entry_point="ldt.fast_carracing:FastCarRacing",
        max_episode_steps=1000,
        reward_threshold=900,
    )


def __getattr__(name: str):
    # `ldt.load_policy` imports torch and the models only when first used: `import ldt` stays light
    if name in ("load_policy", "Policy"):
        from ldt import api

        return getattr(api, name)
    raise AttributeError(f"module 'ldt' has no attribute {name!r}")
