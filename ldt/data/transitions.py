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

from ldt.data.contracts import ContractError, read_columns


@dataclass
class StepColumns:
    """The per-frame columns the window loader does not read: a transition's reward and how its episode ended."""

    reward: np.ndarray     # (N,) float32, the reward for a_t
    done: np.ndarray       # (N,) bool: the episode ended after a_t (terminated or truncated)
    truncated: np.ndarray  # (N,) bool: ... because it was cut (time limit, --max-steps), not by the env

    @property
    def terminated(self) -> np.ndarray:
        """Ended by the env (off the playfield, a finished lap), not cut."""
        return self.done & ~self.truncated


def step_columns(episodes) -> StepColumns:
    """Rewards and end flags of the frames `episodes` (an `ldt.data.windows.LatentEpisodes`) kept, from its dataset.

    The same parquet rows as the loader's latents, matched by episode index and checked to line up, so a policy
    or top-% filter applies to both alike; one reader for the world model's and the peers' transitions.
    """
    cols = read_columns(episodes.root, ["episode_index", "next.reward", "next.done", "next.truncated"])
    keep = np.isin(cols["episode_index"], np.unique(episodes.episode_index))
    ep = cols["episode_index"][keep]
    if len(ep) != episodes.num_frames or np.any(ep != episodes.episode_index):
        raise ContractError(f"{episodes.repo_id}: reward rows do not line up with the latent rows")
    reward = cols["next.reward"][keep].astype(np.float32)
    if not np.all(np.isfinite(reward)):
        bad = int(np.flatnonzero(~np.isfinite(reward))[0])
        raise ContractError(f"{episodes.repo_id}: next.reward is not finite at row {bad}")
    return StepColumns(reward, cols["next.done"][keep].astype(bool), cols["next.truncated"][keep].astype(bool))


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
        cols = step_columns(episodes)
        r, term = cols.reward, cols.terminated.astype(np.float32)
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


__all__ = ["StepColumns", "Transitions", "step_columns"]
