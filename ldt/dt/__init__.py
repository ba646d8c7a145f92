"""The Decision Transformer in latent space (Chen et al. 2021): config and model."""

from ldt.dt.configuration_dt import PRESETS, DTConfig
from ldt.dt.modeling_dt import DecisionTransformer

__all__ = ["DTConfig", "DecisionTransformer", "PRESETS"]
