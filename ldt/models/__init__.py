"""Every model ldt trains or loads: `registry` (offline model types by `model_type`), `encoders` (encoder
types), and one package per model: `vae/`, `dt/`, `bc/`, `peers/` (d3rlpy), `ppo/` (SB3 behaviour policies)."""
