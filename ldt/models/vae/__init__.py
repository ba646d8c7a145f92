"""The VAE-GAN representation model: `VAEGAN`, its `VAEGANConfig`, and the size presets."""

# Names load on first use (PEP 562): importing a configuration, or `ldt VERB --help`, imports no torch; the imports
# are spelled out so that tests/test_architecture.py sees every edge.


def __getattr__(name: str):
    if name in ('PRESETS', 'VAEGANConfig', 'preset_config'):
        from ldt.models.vae import configuration_vaegan as module
    elif name == "VAEGAN":
        from ldt.models.vae import modeling_vaegan as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(module, name)


__all__ = ['PRESETS', 'VAEGAN', 'VAEGANConfig', 'preset_config']
