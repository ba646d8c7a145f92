"""The VAE-GAN representation model: `VAEGAN`, its `VAEGANConfig`, and the size presets."""

from ldt.models.vae.configuration_vaegan import PRESETS, VAEGANConfig, preset_config
from ldt.models.vae.modeling_vaegan import VAEGAN

__all__ = ["VAEGAN", "VAEGANConfig", "PRESETS", "preset_config"]
