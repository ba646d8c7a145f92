"""Encoding a raw dataset into its latent derivative: `latents` (frames through an encoder), `dataset` (the
latent dataset written), `shards` (the same work as datatrove tasks)."""
