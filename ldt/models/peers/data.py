"""A latent LeRobotDataset as d3rlpy's MDPDataset: latents, actions, rewards, terminals and timeouts, per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ldt.data.contracts import ContractError, read_columns


@dataclass
class Transitions:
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


def load_transitions(episodes) -> Transitions:
    """Rewards and end flags of the frames `episodes` (an `ldt.data.windows.LatentEpisodes`) kept, from its dataset.

    The latents and actions are the loader's own arrays (so a policy or top-% filter applies alike); the
    reward and done/truncated columns, which the window loader does not read, come from the same parquet
    rows, matched by episode index.
    """
    cols = read_columns(episodes.root, ["episode_index", "next.reward", "next.done", "next.truncated"])
    keep = np.isin(cols["episode_index"], np.unique(episodes.episode_index))
    ep = cols["episode_index"][keep]
    if len(ep) != episodes.num_frames or np.any(ep != episodes.episode_index):
        raise ContractError(f"{episodes.repo_id}: reward rows do not line up with the latent rows")
    rewards = cols["next.reward"][keep].astype(np.float32)
    if not np.all(np.isfinite(rewards)):
        bad = int(np.flatnonzero(~np.isfinite(rewards))[0])
        raise ContractError(f"{episodes.repo_id}: next.reward is not finite at row {bad}")
    done = cols["next.done"][keep].astype(bool)
    truncated = cols["next.truncated"][keep].astype(bool)
    last = np.zeros(len(ep), bool)
    last[episodes.episode_ends - 1] = True
    terminals = done & ~truncated & last
    # every episode must end in exactly one of the two for d3rlpy's episode splitter; a last frame the env
    # did not terminate (a --max-steps cut) is a timeout, so its value is bootstrapped rather than zeroed
    timeouts = last & ~terminals
    return Transitions(observations=episodes.states, actions=episodes.actions, rewards=rewards,
                       terminals=terminals.astype(np.float32), timeouts=timeouts.astype(np.float32))


__all__ = ["Transitions", "load_transitions"]
