"""What `ldt train-policy` leaves beside the model: the episode log's learning curve and the model card."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ldt.models.ppo.config import CURVE_PNG, EPISODES_CSV
from ldt.cards.ppo import write_ppo_card


def read_episodes(out: str | Path) -> np.ndarray:
    """(N, 4) float array: timesteps, env_steps, return, length of every logged training episode."""
    path = Path(out) / EPISODES_CSV
    rows = [r for r in csv.reader(path.open()) if r and r[0] != "timesteps"] if path.exists() else []
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def plot_learning_curve(out: str | Path, title: str = "", window: int = 10) -> Path:
    """learning_curve.png: per-episode returns and their running mean against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = read_episodes(out)
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(eps):
        x, r = eps[:, 1], eps[:, 2]
        ax.scatter(x, r, s=6, alpha=0.35, label="episode return")
        w = min(window, len(r))
        ax.plot(x[w - 1:], np.convolve(r, np.ones(w) / w, mode="valid"), color="C1",
                label=f"mean of last {w} episodes")
        ax.legend(loc="lower right")
    ax.set_xlabel("env steps (frames)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out) / CURVE_PNG
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_card(out: Path, config: dict) -> None:
    """README.md of a train-policy checkpoint (ldt/cards/ppo.py writes it)."""
    write_ppo_card(out, config, CURVE_PNG)
