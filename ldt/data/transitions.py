"""A latent dataset as transitions for a world model: latents, actions, rewards and ends as torch tensors, with
windows of history gathered in bulk (the newest step last, left-padded at an episode's start).

Row t holds z_t, a_t, r_t (the reward for a_t) and whether the episode terminated after a_t (`next.done` and not
`next.truncated`: off the track or a finished lap, not the step limit). The model reads, for each history step j,
(z_j, a_j, r_{j-1}): the reward of the step before is known when a_j is chosen, r_j is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ldt.data.contracts import read_columns


@dataclass
class Transitions:
    z: torch.Tensor            # (N, D) float32
    a: torch.Tensor            # (N, 3)
    r: torch.Tensor            # (N,) reward for a_t
    prev_r: torch.Tensor       # (N,) r_{t-1}, 0 at an episode's start
    term: torch.Tensor         # (N,) float: terminated after a_t
    start: np.ndarray          # (N,) first row of each row's episode
    end: np.ndarray            # (N,) one past the last row of each row's episode
    episode: np.ndarray        # (N,) episode_index

    @classmethod
    def from_episodes(cls, episodes) -> "Transitions":
        """From an `ldt.data.windows.LatentEpisodes` (its rows are in `index` order, as read_columns returns)."""
        cols = read_columns(episodes.root, ["next.reward", "next.done", "next.truncated", "episode_index"])
        keep = np.isin(cols["episode_index"], np.unique(episodes.episode_index))
        r = cols["next.reward"][keep].astype(np.float32)
        term = (cols["next.done"][keep].astype(bool) & ~cols["next.truncated"][keep].astype(bool)).astype(np.float32)
        start = episodes.row_episode_start
        end = np.repeat(episodes.episode_ends, episodes.episode_ends - episodes.episode_starts)
        prev = np.concatenate([[0.0], r[:-1]]).astype(np.float32)
        prev[np.arange(len(r)) == start] = 0.0
        z = episodes.states[:, :episodes.latent_dim]
        return cls(torch.from_numpy(np.array(z, np.float32)), torch.from_numpy(np.array(episodes.actions, np.float32)),
                   torch.from_numpy(r), torch.from_numpy(prev), torch.from_numpy(term), start, end,
                   episodes.episode_index)

    def to(self, device) -> "Transitions":
        """The same transitions with their tensors on `device` (the index arrays stay numpy)."""
        move = {k: getattr(self, k).to(device) for k in ("z", "a", "r", "prev_r", "term")}
        return Transitions(**move, start=self.start, end=self.end, episode=self.episode)

    def rows_of(self, episodes) -> np.ndarray:
        return np.flatnonzero(np.isin(self.episode, np.asarray(list(episodes), dtype=np.int64)))

    def history(self, t: np.ndarray, h: int) -> tuple[torch.Tensor, ...]:
        """Windows of `h` steps ending at rows `t` (any shape S): z (S, h, D), a (S, h, 3), prev r (S, h), mask."""
        idx = t[..., None] - (h - 1) + np.arange(h)
        mask = idx >= self.start[t][..., None]
        idx = np.where(mask, idx, t[..., None])
        m = torch.from_numpy(mask).float().to(self.z.device)
        return (self.z[idx] * m.unsqueeze(-1), self.a[idx] * m.unsqueeze(-1), self.prev_r[idx] * m, m)


__all__ = ["Transitions"]
