"""The Decision Transformer in latent space (Chen et al. 2021) and Reinformer on its network: configs and models."""

from ldt.models.dt.configuration_dt import PRESETS, DTConfig
from ldt.models.dt.configuration_reinformer import ReinformerConfig
from ldt.models.dt.modeling_dt import DecisionTransformer
from ldt.models.dt.modeling_reinformer import Reinformer, expectile_loss


def reinformer_entry():
    """(model class, config class, presets) of model type "reinformer", for the ldt.models.registry registry."""
    return Reinformer, ReinformerConfig, PRESETS


__all__ = ["DTConfig", "DecisionTransformer", "PRESETS", "ReinformerConfig", "Reinformer", "expectile_loss",
           "reinformer_entry"]
