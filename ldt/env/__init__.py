"""CarRacing-v3 as ldt drives it: `factory` (make_env, the Renderer, the observation transform), the renderers
named for what they draw (`exact_renderer`: pixel-identical to gymnasium's; `lowres_renderer`: drawn at the
observation's resolution), `lockstep` (B envs stepped together) and `lerobot_layout` (LeRobot's env layout)."""
