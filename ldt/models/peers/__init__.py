"""Offline-RL peers from d3rlpy (IQL, CQL, TD3+BC, d3rlpy's Decision Transformer, and MOPO on d3rlpy's SAC) on ldt's latent datasets."""

from ldt.models.peers.configuration_peers import PEER_TYPES, PRESETS, PeerConfig, preset_values


def registry_entry(model_type: str):
    """(model class, config class, presets) for `ldt.models.registry.register_model`: imports d3rlpy only when used."""

    def load():
        from ldt.models.peers.modeling_peers import PeerModel

        return PeerModel, PeerConfig, {p: preset_values(model_type, p) for p in PRESETS}

    return load


__all__ = ["PEER_TYPES", "PRESETS", "PeerConfig", "preset_values", "registry_entry"]
