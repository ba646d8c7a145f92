"""QDT-style relabelling: a value function fitted on a latent dataset, and a dataset with the relabelled return-to-go column."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from ldt.data.imagined import require_real
from ldt.data.relabel_config import DEFAULT_COLUMN, RETURN_SCALE, ValueConfig
from ldt.core.atomic import atomic_dir
from ldt.cards.datasets import write_relabelled_card
from ldt.data.contracts import ContractError, dataset_hash, read_columns, read_ldt_meta, write_ldt_meta
from ldt.core.runs import refuse_existing, write_marker
from ldt.models.dt import expectile_loss
from ldt.data.windows import LatentEpisodes




class ValueMLP(nn.Module):
    """V(s): standardised latent -> MLP -> a return in units of RETURN_SCALE."""

    def __init__(self, state_dim: int, hidden: int, n_layer: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(state_dim))
        self.register_buffer("std", torch.ones(state_dim))
        layers, width = [], state_dim
        for _ in range(n_layer):
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        self.net = nn.Sequential(*layers, nn.Linear(width, 1))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.net((states - self.mean) / self.std).squeeze(-1)                     # (B,)


def value_inputs(states: np.ndarray, timesteps: np.ndarray | None, config: ValueConfig) -> np.ndarray:
    """V's input rows: the latent, and where `config.use_timestep` the step t / 1000 as one more column."""
    states = np.asarray(states, dtype=np.float32)
    if not config.use_timestep:
        return states
    if timesteps is None:
        raise ValueError("use_timestep needs the frames' timesteps")
    t = (np.asarray(timesteps, dtype=np.float32) / 1000.0).reshape(-1, 1)
    return np.concatenate([states, t], axis=1)                                          # (N, D + 1)


def fit_value(states: np.ndarray, returns: np.ndarray, config: ValueConfig) -> tuple[ValueMLP, dict]:
    """Fit V on (N, F) inputs (`value_inputs`) and their (N,) returns-to-go; returns (model in eval mode, summary)."""

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    x = torch.from_numpy(np.array(states, dtype=np.float32))                             # (N, D), a copy
    y = torch.from_numpy(np.asarray(returns, dtype=np.float32) / RETURN_SCALE)           # (N,)
    model = ValueMLP(x.shape[1], config.hidden_size, config.n_layer)
    model.mean.copy_(x.mean(0))
    model.std.copy_(x.std(0).clamp_min(1e-6))
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    # cosine decay to 0: a constant lr leaves the fit wandering with the minibatch noise, which at
    # tau = 0.9 is biased (the few samples above the expectile carry most of the gradient)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.steps)
    losses = []
    for _ in range(config.steps):
        idx = torch.from_numpy(rng.integers(0, len(x), size=config.batch_size))
        loss = expectile_loss(model(x[idx]), y[idx], config.expectile)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
    model.eval()
    tail = losses[-max(1, len(losses) // 10):]
    return model, {"final_loss": float(np.mean(tail)), "first_loss": losses[0]}


@torch.no_grad()
def predict_values(model: ValueMLP, states: np.ndarray, batch: int = 8192) -> np.ndarray:
    """V(s) for (N, D) latents, in return units (float64 (N,))."""
    out = [model(torch.as_tensor(np.array(states[i:i + batch], dtype=np.float32))).double()
           for i in range(0, len(states), batch)]
    return torch.cat(out).numpy() * RETURN_SCALE


def relabel_returns(rewards: np.ndarray, values: np.ndarray, episode_index: np.ndarray) -> np.ndarray:
    """QDT's backward pass over each episode: R_last = r_last, R_t = r_t + max(R_{t+1}, V(s_{t+1})).

    rewards, values, episode_index: (N,) rows in dataset order, episodes contiguous; values[t] = V(s_t).
    Returns float32 (N,). Accumulated in float64, as `contracts.return_to_go`.
    """
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    ep = np.asarray(episode_index).reshape(-1)
    if not (len(r) == len(v) == len(ep)):
        raise ValueError(f"rewards, values and episode_index differ in length: {len(r)}, {len(v)}, {len(ep)}")
    out = np.empty_like(r)
    ends = np.concatenate([np.flatnonzero(np.diff(ep)) + 1, [len(r)]])
    start = 0
    for end in ends:
        nxt = r[end - 1]
        out[end - 1] = nxt
        for t in range(end - 2, start - 1, -1):
            nxt = r[t] + max(nxt, v[t + 1])
            out[t] = nxt
        start = end
    return out.astype(np.float32)


def relabel_dataset(dataset: str, out: str | Path, column: str = DEFAULT_COLUMN,
                    value: ValueConfig | None = None, value_fn=None, repo_id: str | None = None,
                    progress: bool = True) -> dict:
    """Write the derivative of latent `dataset` with the relabelled column `column` to `out`; returns a summary.

    `value_fn` ((N, D) latents -> (N,) values in return units) replaces the fitted MLP (tests, or a value
    learnt elsewhere, e.g. IQL's); then `value` is not used.
    """
    from lerobot.datasets.dataset_tools import add_features, recompute_stats

    from ldt.core.thirdparty import quiet_lerobot_bars
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = Path(out)
    refuse_existing(out)  # before any work (ldt.core.runs)
    t0 = time.time()
    episodes = LatentEpisodes.load(dataset)
    require_real(episodes.meta, str(dataset), "relabelling (its value model)")
    root = Path(episodes.root)
    info = json.loads((root / "meta" / "info.json").read_text())
    if column in info["features"]:
        raise ContractError(f"{dataset}: already has a column {column!r}; pass another --column")
    rewards = read_columns(root, ["next.reward"])["next.reward"].astype(np.float64)      # (N,) index order
    values, value_meta = _values(episodes, value or ValueConfig(), value_fn)
    relabelled = relabel_returns(rewards, values, episodes.episode_index)                 # (N,)

    src_meta = read_ldt_meta(root)
    repo_id = repo_id or f"local/{out.name}"
    # written beside --out and swapped in whole at the end (ldt.core.runs): a kill never leaves half a dataset
    with atomic_dir(out, create=False) as tmp:
        # read from the resolved folder (a local one, or the Hub snapshot already downloaded)
        source = LeRobotDataset(f"local/{root.name}", root=root)
        # add_features fills the column file by file in parquet row order; rows are in index order
        # (read_columns sorts by index), so check that the files hold them so before relying on it
        order = read_columns(root, ["index"])["index"]
        if not np.array_equal(order, np.arange(len(order))):
            raise ContractError(f"{dataset}: `index` is not 0..N-1 in order; cannot align a new column")
        spec = {"dtype": "float32", "shape": [1], "names": None}
        with quiet_lerobot_bars():
            new = add_features(source, {column: (relabelled.reshape(-1, 1), spec)}, output_dir=tmp, repo_id=repo_id)
        recompute_stats(new)  # add_features writes no stats for the new column
        back = read_columns(tmp, [column])[column]
        if not np.array_equal(back.astype(np.float32), relabelled):
            raise RuntimeError("the written column does not read back equal to the relabelled returns")
        meta = {**src_meta,
                "parent": {**episodes.record(), "content_hash": dataset_hash(root)},
                "relabel": {"method": "qdt", "column": column,
                            "formula": "R_T = r_T; R_t = r_t + max(R_{t+1}, V(s_{t+1}))", "value": value_meta}}
        write_ldt_meta(tmp, meta)
        starts = episodes.episode_starts
        write_relabelled_card(tmp, root / "README.md", repo_id, meta, float(episodes.returns_to_go[starts].mean()),
                              float(relabelled[starts].mean()))
        write_marker(tmp, "relabel")  # ldt.core.runs: the folder says which verb made it
    summary = _summary(episodes, column, relabelled, t0)
    if progress:
        print(f"ldt relabel: {summary['episodes']} episodes, column {column!r}: episode return "
              f"{summary['mean_return']:.1f} -> {summary['mean_relabelled_return']:.1f} on average, "
              f"{100 * summary['raised_frames']:.1f}% of frames raised; {out} ({summary['seconds']:.1f} s)")
    return summary


def _values(episodes, value: ValueConfig, value_fn) -> tuple[np.ndarray, dict]:
    """V(s) of every frame (return units) and its provenance: the fitted expectile MLP, or `value_fn`'s."""
    if value_fn is None:
        inputs = value_inputs(episodes.states, episodes.timesteps, value)
        model, fit = fit_value(inputs, episodes.returns_to_go, value)
        values = predict_values(model, inputs)
        value_meta = {"kind": "expectile-mlp", **asdict(value), **fit, "return_scale": RETURN_SCALE,
                      "target": "return_to_go"}
    else:
        values = np.asarray(value_fn(episodes.states), dtype=np.float64).reshape(-1)
        value_meta = {"kind": "given", "name": getattr(value_fn, "__name__", type(value_fn).__name__)}
    if values.shape != (episodes.num_frames,) or not np.all(np.isfinite(values)):
        raise ContractError(f"value function gave {values.shape} values (finite: {np.isfinite(values).all()}), "
                            f"expected {episodes.num_frames} finite ones")
    return values, value_meta


def _summary(episodes, column: str, relabelled: np.ndarray, t0: float) -> dict:
    starts = episodes.episode_starts
    return {"frames": episodes.num_frames, "episodes": episodes.num_episodes, "column": column,
            "mean_return": float(episodes.returns_to_go[starts].mean()),
            "mean_relabelled_return": float(relabelled[starts].mean()),
            "raised_frames": float(np.mean(relabelled > episodes.returns_to_go + 1e-3)),
            "seconds": time.time() - t0}


