"""Collecting episodes: `recording` (one rollout, written as a one-episode part), `parts` (parts merged into the
published dataset), `shards` (the same work as datatrove tasks)."""
