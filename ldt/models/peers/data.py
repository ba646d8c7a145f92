"""A latent LeRobotDataset as d3rlpy's MDPDataset: latents, actions, rewards, terminals and timeouts, per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ldt.data.transitions import step_columns


@dataclass
class MDPColumns:
    """The columns d3rlpy needs, rows in `index` order (episodes contiguous)."""

    observations: np.ndarray   # float32 (N, D)
    actions: np.ndarray        # float32 (N, 3)
    rewards: np.ndarray        # float32 (N,)
    terminals: np.ndarray      # float32 (N,): the env ended the episode (off the playfield, lap finished)
    timeouts: np.ndarray       # float32 (N,): the episode was cut (time limit or --max-steps)

    def to_mdp_dataset(self, stack: int = 1):
        """d3rlpy.dataset.MDPDataset of these rows (rewards unscaled: d3rlpy's reward scaler scales them).

        `stack` > 1: each transition's observation is the last `stack` latents, oldest first and zero-padded
        before the episode's start, stacked when a batch is sampled (d3rlpy's FrameStackTransitionPicker), so
        a K = 20 history costs no K-fold copy of the dataset in memory.
        """
        from ldt.core.thirdparty import quiet_d3rlpy

        quiet_d3rlpy()
        from d3rlpy.constants import ActionSpace
        from d3rlpy.dataset import FrameStackTransitionPicker, MDPDataset

        picker = FrameStackTransitionPicker(n_frames=stack) if stack > 1 else None
        return MDPDataset(observations=self.observations, actions=self.actions,
                          rewards=self.rewards.reshape(-1, 1),
                          terminals=self.terminals, timeouts=self.timeouts,
                          action_space=ActionSpace.CONTINUOUS, action_size=3, transition_picker=picker)


def mdp_columns(episodes) -> MDPColumns:
    """d3rlpy's columns of the frames `episodes` (an `ldt.data.windows.LatentEpisodes`) kept."""
    cols = step_columns(episodes)
    last = np.zeros(len(cols.reward), bool)
    last[episodes.episode_ends - 1] = True
    terminals = cols.terminated & last
    # every episode must end in exactly one of the two for d3rlpy's episode splitter; a last frame the env
    # did not terminate (a --max-steps cut) is a timeout, so its value is bootstrapped rather than zeroed
    timeouts = last & ~terminals
    return MDPColumns(observations=episodes.states, actions=episodes.actions, rewards=cols.reward,
                       terminals=terminals.astype(np.float32), timeouts=timeouts.astype(np.float32))


__all__ = ["MDPColumns", "mdp_columns"]
