"""What `ldt train-policy` leaves beside the model: the episode log's learning curve and the model card."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ldt.ppo.config import CURVE_PNG, EPISODES_CSV
from ldt.cards.checkpoints import save_model_card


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
    ev = config.get("eval")
    hp = config["hyperparameters"]
    lines = ["---", "library_name: " + config["library"], "tags:", "- reinforcement-learning",
             "- CarRacing-v3", "- ldt", f"- {config['algo']}"]
    if ev:  # the model-index itself is filled by ldt.cards from config["eval"]
        lines += [f"model_name: {config['algo']}-CarRacing-v3"]
    lines += ["---", "", f"# {config['sb3_class']} ({config['policy']}) on CarRacing-v3 — ldt behaviour policy", "",
              f"Trained with `ldt train-policy {config['algo']} --preset {config['preset']}` "
              f"for {config.get('num_timesteps', '?')} timesteps "
              f"({config.get('num_timesteps', 0) * config['action_repeat']} env frames) on `{config['env_id']}`.",
              f"Observations: {config['transform']['size']}x{config['transform']['size']} "
              f"{'grayscale' if config['transform']['grayscale'] else 'RGB'}, frame stack {config['frame_stack']}, "
              f"action repeat {config['action_repeat']}.", ""]
    if ev:
        lines += ["## Evaluation", "", "Stochastic actions (as used for data collection), raw env, "
                  f"seeds {ev['seeds'][0]}..{ev['seeds'][-1]}"
                  + (f", {ev['max_steps']}-step episodes" if ev.get("max_steps") else "") + ".", "",
                  "| episodes | mean return | std |", "|---|---|---|",
                  f"| {ev['episodes']} | {ev['mean']:.2f} | {ev['std']:.2f} |", ""]
    if config.get("steps_per_s"):
        lines += [f"Training throughput: {config['steps_per_s']:.1f} timesteps/s over "
                  f"{config.get('train_seconds') or 0:.0f} s (last session; CPU, wall clock).", ""]
    lines += ["## Hyperparameters", "", "| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in hp.items()]
    lines += ["", "## Use", "", "```", f"ldt collect --policy {config['algo']}:THIS_FOLDER --episodes 10 --out DATA",
              f"ldt eval --policy {config['algo']}:THIS_FOLDER --episodes 10", "```", "",
              f"![learning curve]({CURVE_PNG})", ""]
    save_model_card(out, "\n".join(lines), config, kind="online-policy")
