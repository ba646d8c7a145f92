"""The world model: latent dynamics learned from a latent dataset (`ldt train-world-model`), for dreams
(ldt.models.world.dreaming; a policy is evaluated in them by ldt.evaluation.dream)."""

from ldt.models.world.configuration_world import PRESETS, WorldModelConfig, preset_config
from ldt.models.world.modeling_world import WorldModel

__all__ = ["PRESETS", "WorldModel", "WorldModelConfig", "preset_config"]
