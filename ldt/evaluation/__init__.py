"""Evaluating policies and choosing on validation seeds: `loop` (episodes in the env), `shards`, `target_search`,
`checkpoint_choice`, `selection_record`, `probe` (linear probes of the latents)."""
