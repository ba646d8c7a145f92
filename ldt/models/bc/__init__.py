"""Behaviour cloning baselines in latent space: a return-free transformer and an MLP."""

from ldt.models.bc.configuration_bc import PRESETS, BCConfig, BCMLPConfig, mlp_presets
from ldt.models.bc.modeling_bc import BCMLP, BCTransformer, bc_model_class

__all__ = ["BCConfig", "BCMLPConfig", "BCTransformer", "BCMLP", "bc_model_class", "PRESETS", "mlp_presets"]
