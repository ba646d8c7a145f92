"""Training windows from a latent dataset: columns read once into numpy, K-step windows gathered in bulk.

Usage::

    from ldt.data.windows import LatentEpisodes, WindowDataset

    episodes = LatentEpisodes.load("path/or/hub-id", policies=[0, 2])   # checks the latent contract
    rng = np.random.default_rng(0)
    batch = episodes.sample(rng, batch_size=64, context=20)              # dict of numpy arrays
    # or, for a torch DataLoader / trainer (an endless stream of batches of torch tensors):
    stream = WindowDataset(episodes, context=20, batch_size=64, seed=0)
    batch = next(iter(stream))

A batch holds, for B windows of K steps each (oldest first, the window's last step is "now"):

| key             | dtype, shape       | meaning                                                    |
|-----------------|--------------------|------------------------------------------------------------|
| `states`        | float32 (B, K, D)  | `observation.latent` (D + 7 with `use_state`: the latent,  |
|                 |                    | then the car's telemetry `observation.state`)              |
| `actions`       | float32 (B, K, 3)  | `action` taken at each step                                |
| `returns_to_go` | float32 (B, K, 1)  | the dataset's `return_to_go` column (never recomputed)     |
| `timesteps`     | int64   (B, K)     | `frame_index` (step within the episode)                    |
| `mask`          | bool    (B, K)     | False on left padding: steps before the episode's start    |
| `loss_mask`     | bool    (B, K)     | only with imagined data: the steps whose action is learned |
|                 |                    | (a dreamt window's real prefix is context, not a target)   |

`ldt train` calls `LatentEpisodes.sample` in its loop (a gather costs well under a training step,
so no worker processes are needed); `WindowDataset` wraps the same sampler for a DataLoader.

Windows are chosen by their last step, drawn uniformly over every frame of the (filtered) data,
so an episode is sampled in proportion to its length and every frame is "now" equally often.
A window whose end is fewer than K-1 steps into its episode is left-padded with zeros (mask
False, timestep 0): the same shape a policy sees in its first steps of an evaluation episode.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import IterableDataset

from ldt.data.contracts import LATENT_KEY, STATE_KEY, ContractError, check_ldt_dataset, read_columns
from ldt.core.errors import ConfigError, DataError
from ldt.hub import resolve_dataset

# what the loader needs from the parquet files; the rest (reward, done, task) is not read
_COLUMNS = (LATENT_KEY, "action", "return_to_go", "frame_index", "episode_index", "policy_index", "seed", "index")
BATCH_KEYS = ("states", "actions", "returns_to_go", "timesteps", "mask")


@dataclass
class LatentEpisodes:
    """A latent dataset's columns as numpy arrays (rows in `index` order), plus episode bounds."""

    states: np.ndarray          # float32 (N, D)
    actions: np.ndarray         # float32 (N, 3)
    returns_to_go: np.ndarray   # float32 (N,)
    timesteps: np.ndarray       # int64 (N,)
    episode_index: np.ndarray   # int64 (N,)
    policy_index: np.ndarray    # int64 (N,)
    seeds: np.ndarray           # int64 (N,)
    repo_id: str = ""
    revision: str | None = None
    root: Path | None = None
    meta: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    all_seeds: list[int] = field(default_factory=list)  # env seeds of the whole dataset, before any filter
    telemetry_dim: int = 0  # trailing columns of `states` that are observation.state (use_state), else 0
    imagined_rows: np.ndarray | None = None  # (N,) bool: frames a world model dreamt (`with_imagined`)
    imagined_fraction: float = 0.0           # the share of each batch's windows that end on such a frame
    imagined_source: dict | None = None      # the imagined dataset's identity, which the trainer records
    real_frames: int | None = None           # with imagined episodes appended: the rows of the real data before them

    def __post_init__(self):
        self.states = np.require(self.states, np.float32, ["C"])
        self.actions = np.require(self.actions, np.float32, ["C"])
        n = len(self.states)
        if n == 0:
            raise DataError(f"{self.repo_id or 'latent dataset'}: no frames (after the policy filter)")
        self.check_finite()
        # episodes are contiguous row ranges; a row's episode start is what left-padding stops at
        change = np.flatnonzero(np.diff(self.episode_index)) + 1
        self.episode_starts = np.concatenate([[0], change]).astype(np.int64)         # (E,)
        self.episode_ends = np.concatenate([change, [n]]).astype(np.int64)           # (E,) exclusive
        if len(np.unique(self.episode_index[self.episode_starts])) != len(self.episode_starts):
            raise ContractError(f"{self.repo_id}: episode rows are not contiguous; not a LeRobotDataset in index order")
        lengths = self.episode_ends - self.episode_starts
        self.row_episode_start = np.repeat(self.episode_starts, lengths)            # (N,)

    def check_finite(self) -> None:
        """Refuse NaN/inf anywhere in the float columns, naming the column and the first episode/frame.

        Checked once at load: a single NaN latent, action or return-to-go would otherwise train, with
        exit 0, to an all-NaN checkpoint.
        """
        d = self.latent_dim
        for column, values in ((LATENT_KEY, self.states[:, :d]), (STATE_KEY, self.states[:, d:]),
                               ("action", self.actions), ("return_to_go", self.returns_to_go)):
            bad = ~np.isfinite(values)
            if bad.ndim > 1:
                bad = bad.any(axis=tuple(range(1, bad.ndim)))
            if bad.any():
                row = int(np.argmax(bad))
                raise DataError(f"{self.repo_id or 'latent dataset'}: column {column!r} holds "
                                f"{int(bad.sum())} non-finite row(s) (NaN/inf), the first at episode "
                                f"{int(self.episode_index[row])} frame {int(self.timesteps[row])}")

    # ---- loading ---------------------------------------------------------------------------
    @classmethod
    def load(cls, id_or_dir: str, policies: list[int] | None = None,
             top_percent: float | None = None, use_state: bool = False) -> "LatentEpisodes":
        """Read a latent dataset (Hub id or folder) once; `policies` keeps only those behaviour policies,
        `top_percent` only the best X% of (those) episodes by return (filtered "%BC", as in CORL);
        `use_state` appends the car's telemetry (`observation.state`) to each latent in `states`."""
        from ldt.core.checked_reads import read_json

        resolved = resolve_dataset(id_or_dir)
        root = Path(resolved.root)
        info_path = root / "meta" / "info.json"
        if not info_path.exists():
            raise ContractError(f"{id_or_dir}: no meta/info.json; not a LeRobotDataset")
        info = read_json(info_path)
        if not isinstance(info.get("features"), dict):
            raise ContractError(f"{info_path}: no `features` object; not a LeRobotDataset's info.json")
        meta = check_ldt_dataset(root, "latent", str(id_or_dir))
        dim = int(info["features"][LATENT_KEY]["shape"][0])
        if use_state and STATE_KEY not in info["features"]:
            raise ContractError(f"{id_or_dir}: has no {STATE_KEY!r} column, which use_state (--use-state) "
                                "needs; collect and encode it again with this ldt, or train without the flag")
        raw = read_columns(root, list(_COLUMNS) + ([STATE_KEY] if use_state else []))
        width = raw[LATENT_KEY].shape[1] if raw[LATENT_KEY].ndim == 2 else 1
        if len(raw[LATENT_KEY]) and width != dim:
            raise ContractError(f"{info_path}: {LATENT_KEY!r} has shape ({dim},) but the parquet rows hold "
                                f"{width} values")
        cols = {
            "states": raw[LATENT_KEY].reshape(-1, dim).astype(np.float32, copy=False),        # (N, D)
            "actions": raw["action"].reshape(-1, 3).astype(np.float32, copy=False),         # (N, 3)
            "returns_to_go": raw["return_to_go"].astype(np.float32, copy=False),
            "timesteps": raw["frame_index"].astype(np.int64, copy=False),
            "episode_index": raw["episode_index"].astype(np.int64, copy=False),
            "policy_index": raw["policy_index"].astype(np.int64, copy=False),
            "seeds": raw["seed"].astype(np.int64, copy=False),
        }
        telemetry_dim = 0
        if use_state:  # (N, D + 7): the model normalises both parts with one mean/std (state_stats)
            tel = raw[STATE_KEY].reshape(len(cols["states"]), -1).astype(np.float32, copy=False)
            telemetry_dim = int(tel.shape[1])
            cols["states"] = np.concatenate([cols["states"], tel], axis=1)
        all_seeds = sorted(int(x) for x in np.unique(cols["seeds"]))
        if policies is not None:
            known = set(np.unique(cols["policy_index"]).tolist())
            wanted = sorted(set(int(p) for p in policies))
            missing = [p for p in wanted if p not in known]
            if missing:
                raise ContractError(f"{id_or_dir}: no episodes of policy index {missing}; "
                                    f"the data has policy indices {sorted(known)}")
            keep = np.isin(cols["policy_index"], wanted)
            cols = {k: np.ascontiguousarray(v[keep]) for k, v in cols.items()}
        if top_percent is not None:
            keep = np.isin(cols["episode_index"], top_episodes(cols["episode_index"], cols["returns_to_go"],
                                                               top_percent))
            cols = {k: np.ascontiguousarray(v[keep]) for k, v in cols.items()}
        return cls(**cols, repo_id=resolved.repo_id, revision=resolved.revision, root=root, meta=meta, info=info,
                   all_seeds=all_seeds, telemetry_dim=telemetry_dim)

    # ---- facts the trainer records ---------------------------------------------------------
    def record(self) -> dict:
        """This dataset's provenance record (ldt.hub.ids.Resolved.record): a Hub id with its commit, or a local
        folder by its absolute path (`local: true`), so a checkpoint trained from `mine/latent` names a folder that
        is found from any directory (a world model re-reads its dataset to dream) and never reads as a Hub id."""
        from ldt.hub.ids import Resolved

        local = self.revision is None  # a Hub copy always has its commit
        return Resolved(str(self.repo_id), Path(self.root).resolve(), self.revision, local=local).record()

    @property
    def latent_dim(self) -> int:
        return int(self.states.shape[1]) - int(self.telemetry_dim)

    @property
    def input_dim(self) -> int:
        """Width of `states`: the latent dim, plus the telemetry's where loaded with use_state."""
        return int(self.states.shape[1])

    @property
    def num_frames(self) -> int:
        return int(len(self.states))

    @property
    def num_episodes(self) -> int:
        return int(len(self.episode_starts))

    def episode_returns(self) -> np.ndarray:
        """Each episode's total return: its first frame's return-to-go (float32 (E,))."""
        return self.returns_to_go[self.episode_starts]

    def env_seeds(self) -> list[int]:
        """Every env seed in the data, sorted (an evaluation must avoid them)."""
        return sorted(int(s) for s in np.unique(self.seeds))

    def state_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-dimension mean and std of `states` (latents, and telemetry with use_state), for normalising
        the model's state input."""
        mean = self.states.mean(axis=0, dtype=np.float64)
        std = self.states.std(axis=0, dtype=np.float64)
        return mean.astype(np.float32), np.maximum(std, 1e-6).astype(np.float32)

    # ---- windows ---------------------------------------------------------------------------
    def window_indices(self, ends: np.ndarray, context: int) -> tuple[np.ndarray, np.ndarray]:
        """Row indices (B, K) of the windows ending at rows `ends`, and their padding mask (B, K)."""
        ends = np.asarray(ends, dtype=np.int64)
        offsets = np.arange(-(context - 1), 1, dtype=np.int64)                       # (K,) oldest first
        idx = ends[:, None] + offsets[None, :]                                         # (B, K)
        mask = idx >= self.row_episode_start[ends][:, None]                            # (B, K)
        # padded slots point at the episode's first row (a valid row) and are zeroed afterwards
        idx = np.maximum(idx, self.row_episode_start[ends][:, None])
        return idx, mask

    def windows(self, ends: np.ndarray, context: int, as_torch: bool = False) -> dict:
        """The windows ending at rows `ends` (see the module docstring for the keys)."""
        idx, mask = self.window_indices(ends, context)
        b, k = idx.shape
        flat = idx.reshape(-1)                                                         # (B*K,)
        mask_t = torch.from_numpy(mask)
        # np.take is a single-threaded row gather at memory speed: as fast as torch's index_select
        # on one thread, and it cannot stall on a second thread when the cores are busy
        states = torch.from_numpy(np.take(self.states, flat, axis=0).reshape(b, k, -1))    # (B, K, D)
        actions = torch.from_numpy(np.take(self.actions, flat, axis=0).reshape(b, k, -1))  # (B, K, 3)
        rtg = torch.from_numpy(self.returns_to_go[idx]).unsqueeze(-1)                  # (B, K, 1)
        timesteps = torch.from_numpy(self.timesteps[idx])                              # (B, K)
        pad_b, pad_k = np.nonzero(~mask)
        if len(pad_b):
            # few windows touch an episode start: zero just those slots (a boolean-mask write of
            # the whole batch would cost more than the gather itself)
            pb, pk = torch.from_numpy(pad_b), torch.from_numpy(pad_k)
            states[pb, pk] = 0.0
            actions[pb, pk] = 0.0
            rtg[pb, pk] = 0.0
            timesteps[pb, pk] = 0
        batch = {"states": states, "actions": actions, "returns_to_go": rtg, "timesteps": timesteps, "mask": mask_t}
        if self.imagined_rows is not None:
            # a window ending on a dreamt frame reads its real prefix as context but learns only the dreamt
            # actions: the prefix's actions are those of whichever behaviour policy drove that real episode
            dreamt = self.imagined_rows[idx]
            batch["loss_mask"] = torch.from_numpy(mask & (dreamt | ~self.imagined_rows[ends][:, None]))
        if not as_torch:
            batch = {k_: v.numpy() for k_, v in batch.items()}
        return batch

    def sample_ends(self, rng: np.random.Generator, batch_size: int) -> np.ndarray:
        """End rows drawn uniformly over all frames: episodes proportional to their length. With imagined data,
        round(fraction × batch) ends on dreamt frames and the rest on real ones (each uniformly)."""
        if self.imagined_rows is None or not self.imagined_fraction:
            return rng.integers(0, self.num_frames, size=batch_size, dtype=np.int64)
        k = int(round(batch_size * self.imagined_fraction))
        real, dreamt = self._split_rows
        return np.concatenate([real[rng.integers(0, len(real), batch_size - k)],
                               dreamt[rng.integers(0, len(dreamt), k)]])

    @functools.cached_property
    def _split_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(real rows, dreamt rows), found once: sample_ends runs on every training step. The real ends are the real
        dataset's own rows only: an imagined episode's real prefix (a copy of a real episode's start, up to where its
        dream began) is context for its dreamt windows, never an end of its own, else the real share of a batch
        would be reweighted towards those episodes' starts (pilot 2's imagined data: 82-94% of its "real" ends)."""
        return np.arange(self.real_frames), np.flatnonzero(self.imagined_rows)  # (real data holds no dreamt frame)

    def with_imagined(self, other: "LatentEpisodes", fraction: float) -> "LatentEpisodes":
        """These real episodes and `other`'s imagined ones (ldt.data.imagined) in one table, renumbered after
        them; a window ending on a dreamt frame reads its episode's real prefix as context."""
        from dataclasses import replace

        from ldt.data.imagined import IMAGINED_KEY

        if not 0.0 < fraction <= 0.5:
            raise ConfigError(f"imagined fraction must be in (0, 0.5] (at most half a batch), got {fraction}")
        if (other.meta.get("encoder") or {}).get("hash") != (self.meta.get("encoder") or {}).get("hash"):
            raise ContractError(f"{other.repo_id}: imagined in the latents of another encoder than {self.repo_id}'s")
        if other.states.shape[1] != self.states.shape[1]:
            raise ContractError(f"{other.repo_id}: {other.states.shape[1]}-wide latents, {self.repo_id} has "
                                f"{self.states.shape[1]}")
        dreamt = read_columns(other.root, [IMAGINED_KEY])[IMAGINED_KEY].reshape(-1).astype(bool)
        if not dreamt.any():
            raise ContractError(f"{other.repo_id}: no imagined frame to train on")
        cols = {k: np.concatenate([getattr(self, k), getattr(other, k)]) for k in
                ("states", "actions", "returns_to_go", "timesteps", "seeds")}
        cols["episode_index"] = np.concatenate([self.episode_index, other.episode_index + self.episode_index.max() + 1])
        cols["policy_index"] = np.concatenate([self.policy_index, other.policy_index + len(self.meta["policies"])])
        return replace(self, **cols, imagined_rows=np.concatenate([np.zeros(self.num_frames, bool), dreamt]),
                       imagined_fraction=float(fraction), real_frames=self.num_frames,
                       imagined_source={**other.record(), "fraction": float(fraction)})

    def sample(self, rng: np.random.Generator, batch_size: int, context: int, as_torch: bool = False) -> dict:
        if context < 1 or batch_size < 1:  # a config bug, not user input: the CLI refuses 0 at parse time
            raise ConfigError(f"context and batch_size must be >= 1, got {context} and {batch_size}")
        return self.windows(self.sample_ends(rng, batch_size), context, as_torch=as_torch)


def top_episodes(episode_index: np.ndarray, returns_to_go: np.ndarray, percent: float) -> np.ndarray:
    """Episode indices of the best `percent`% episodes by return (each episode's first return-to-go).

    At least one episode is kept (ceil of the share); ties go to the lower episode index.
    """
    if not 0.0 < float(percent) <= 100.0:
        raise ConfigError(f"top percent must be in (0, 100], got {percent}")
    eps, first = np.unique(episode_index, return_index=True)            # (E,), rows in index order
    returns = returns_to_go[first]
    n_keep = max(1, int(np.ceil(len(eps) * float(percent) / 100.0 - 1e-9)))
    order = np.lexsort((eps, -returns))                                   # best return first
    return np.sort(eps[order[:n_keep]])


class WindowDataset(IterableDataset):
    """An endless stream of window batches (dicts of torch tensors) for a DataLoader or a trainer.

    Use with `DataLoader(stream, batch_size=None)` (the stream batches itself); each DataLoader
    worker and each distributed rank (`rank`) draws from its own RNG stream, `seed` + offsets.
    `num_batches` bounds the stream (None: endless).
    """

    def __init__(self, episodes: LatentEpisodes, context: int = 20, batch_size: int = 64, seed: int = 0,
                 rank: int = 0, num_batches: int | None = None):
        super().__init__()
        if context < 1 or batch_size < 1:
            raise ConfigError(f"context and batch_size must be >= 1, got {context} and {batch_size}")
        self.episodes, self.context, self.batch_size = episodes, int(context), int(batch_size)
        self.seed, self.rank, self.num_batches = int(seed), int(rank), num_batches

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        worker = 0 if info is None else info.id
        rng = np.random.default_rng([self.seed, self.rank, worker])
        n = 0
        while self.num_batches is None or n < self.num_batches:
            yield self.episodes.sample(rng, self.batch_size, self.context, as_torch=True)
            n += 1


__all__ = ["LatentEpisodes", "WindowDataset", "BATCH_KEYS", "top_episodes"]
