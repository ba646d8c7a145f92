"""The Decision Transformer in latent space (Chen et al. 2021) and Reinformer on its network: configs and models."""

# Names load on first use (PEP 562): importing a configuration, or `ldt VERB --help`, imports no torch; the imports
# are spelled out so that tests/test_architecture.py sees every edge.


def __getattr__(name: str):
    if name in ('PRESETS', 'DTConfig'):
        from ldt.models.dt import configuration_dt as module
    elif name == "ReinformerConfig":
        from ldt.models.dt import configuration_reinformer as module
    elif name == "DecisionTransformer":
        from ldt.models.dt import modeling_dt as module
    elif name in ('Reinformer', 'expectile_loss'):
        from ldt.models.dt import modeling_reinformer as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(module, name)


def reinformer_entry():
    """(model class, config class, presets) of model type "reinformer", for the ldt.models.registry registry."""
    from ldt.models.dt.configuration_reinformer import PRESETS, ReinformerConfig
    from ldt.models.dt.modeling_reinformer import Reinformer

    return Reinformer, ReinformerConfig, PRESETS


__all__ = ['DTConfig', 'DecisionTransformer', 'PRESETS', 'Reinformer', 'ReinformerConfig', 'expectile_loss', 'reinformer_entry']
