"""The card of an online behaviour policy (`ldt train-policy`, SB3 PPO / PPO-LSTM): training, evaluation and
hyperparameters from its config.json; the Hub fields are filled by ldt.cards.checkpoints."""

from __future__ import annotations

from pathlib import Path

from ldt.cards.checkpoints import save_model_card


def write_ppo_card(out: Path, config: dict, curve_png: str) -> None:
    """README.md of an `ldt train-policy` checkpoint from its config.json (`curve_png`: the learning curve's
    file beside it)."""
    ev = config.get("eval")
    hp = config["hyperparameters"]
    lines = ["---", "library_name: " + config["library"], "tags:", "- reinforcement-learning",
             "- CarRacing-v3", "- ldt", f"- {config['algo']}"]
    if ev:  # the model-index itself is filled from config["eval"] (ldt.cards.checkpoints)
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
              f"![learning curve]({curve_png})", ""]
    save_model_card(out, "\n".join(lines), config, kind="online-policy")


__all__ = ["write_ppo_card"]
