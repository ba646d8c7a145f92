"""Behaviour cloning baselines in latent space: a return-free transformer and an MLP."""

# Names load on first use (PEP 562): importing a configuration, or `ldt VERB --help`, imports no torch; the imports
# are spelled out so that tests/test_architecture.py sees every edge.


def __getattr__(name: str):
    if name in ('PRESETS', 'BCConfig', 'BCMLPConfig', 'mlp_presets'):
        from ldt.models.bc import configuration_bc as module
    elif name in ('BCMLP', 'BCTransformer', 'bc_model_class'):
        from ldt.models.bc import modeling_bc as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(module, name)


__all__ = ['BCConfig', 'BCMLP', 'BCMLPConfig', 'BCTransformer', 'PRESETS', 'bc_model_class', 'mlp_presets']
