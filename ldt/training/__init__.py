"""Every trainer: `offline` (dt, bc, reinformer), `peers` (d3rlpy), `vae` (the VAE-GAN), `ppo` (SB3), and the
shared `snapshots`."""
