"""LeRobot env plugin: registers `ldt_carracing`, ldt's CarRacing, as a LeRobot `EnvConfig` on import.

lerobot-train and lerobot-eval import every installed distribution named `lerobot_env_*`
(`lerobot.utils.import_utils.register_third_party_plugins`), so no command needs to import ldt.
"""

from lerobot_env_ldt.config import CarRacingEnv

__all__ = ["CarRacingEnv"]
