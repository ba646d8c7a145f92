"""A CarRacing-v3 that is pixel-identical to gymnasium's and steps faster (issue 3: in progress)."""

from gymnasium.envs.box2d.car_racing import CarRacing


class FastCarRacing(CarRacing):
    """Same env as gymnasium's CarRacing; rendering hot paths are overridden here."""
