"""ldt: offline driving policies with a Decision Transformer in the latent space of a VAE-GAN."""

from ldt.version import __version__  # noqa: F401  (one definition; pyproject.toml reads it too)

# ldt's two CarRacing-v3 renderers are registered with gymnasium by ldt.env.factory, the one module that makes the
# env: `import ldt` itself stays free of gymnasium (0.5 s), so `ldt --help` is quick.


def __getattr__(name: str):
    # `ldt.load_policy` imports torch and the models only when first used: `import ldt` stays light
    if name in ("load_policy", "Policy"):
        from ldt import api

        return getattr(api, name)
    raise AttributeError(f"module 'ldt' has no attribute {name!r}")
