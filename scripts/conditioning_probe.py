"""Does a DT's return conditioning pick the best driver's behaviour out of its mixture? Offline, on training states.

    python scripts/conditioning_probe.py --policy runs/paper-claim/runs/e303/dt/seed0/selected \
        --dataset runs/paper-claim/data/latent --episodes 4 --targets 0,300,600,900,1200 --out probe

A few episodes of each behaviour policy in the data are replayed from their seeds (physics and rewards checked
against the stored ones), and at every state the best scripted driver says what it would do, its noise and lapses
off: the expert's label (default: the data's best `pursuit` driver by mean return). The DT then acts on the
episodes' real windows as if each episode had been asked for target G from its start (every return-to-go in the
window shifted by G − the episode's return, as `ldt eval --target-return G` conditions it), for each G of
`--targets` and for the data's own returns. Per behaviour policy and G it reports the mean squared distance of the
DT's actions to the recorded ones and to the expert's. If conditioning on a high return picked the best driver
out of the mixture, the distance to the expert on the weaker drivers' states would fall as G rises, towards the
expert's own episodes' level; a DT that imitates the mixture stays near each state's own driver whatever G is.
It reads training data only (no test track): a diagnostic, not a result.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ldt.data.windows import LatentEpisodes
from ldt.env.factory import Renderer, make_env, renderer_of_meta
from ldt.policies import make_policy
from ldt.policies.latent_policy import load_latent_model

OWN, EXPERT = "to_recorded", "to_expert"


def pick_episodes(episodes: LatentEpisodes, per_policy: int, seed: int) -> dict[int, list[int]]:
    """`per_policy` episode positions (into episode_starts) of each behaviour policy, drawn without replacement."""
    rng = np.random.default_rng(seed)
    owner = episodes.policy_index[episodes.episode_starts]
    return {int(p): sorted(rng.choice(np.flatnonzero(owner == p), size=min(per_policy, int((owner == p).sum())),
                                      replace=False).tolist()) for p in np.unique(owner)}


def best_scripted(meta: dict, episodes: LatentEpisodes) -> str:
    """The data's best `pursuit` driver by mean episode return (the one whose intent a label can be replayed)."""
    owner = episodes.policy_index[episodes.episode_starts]
    returns = episodes.returns_to_go[episodes.episode_starts]
    specs = {int(p["index"]): p["spec"] for p in meta.get("policies", [])}
    scripted = [(float(returns[owner == i].mean()), s) for i, s in specs.items()
                if s.startswith("pursuit") and (owner == i).any()]
    if not scripted:
        raise SystemExit(f"{episodes.repo_id}: no pursuit driver in meta/ldt.json's policies; pass --expert SPEC")
    return max(scripted)[1]


def expert_labels(episodes: LatentEpisodes, rows: np.ndarray, rewards: np.ndarray, spec: str,
                  renderer: Renderer) -> np.ndarray:
    """(len(rows), 3): what `spec`, noise and lapses off, does at each of these rows' states (whole episodes),
    replayed with the data's renderer (a scripted driver reads the physics, a pixel policy the frames)."""
    expert = make_policy(spec)
    expert.noise_std, expert.lapse_rate = 0.0, 0.0   # the driver's intent, not its mistakes
    out = np.empty((len(rows), 3), np.float32)
    starts = np.flatnonzero(episodes.row_episode_start[rows] == rows)
    env = make_env(renderer, max_episode_steps=int(episodes.timesteps.max()) + 2)
    try:
        for k, lo in enumerate(starts):
            hi = starts[k + 1] if k + 1 < len(starts) else len(rows)
            seed = int(episodes.seeds[rows[lo]])
            obs, _ = env.reset(seed=seed)
            expert.reset(env, seed)
            for j in range(lo, hi):
                out[j] = expert.act(obs, env)
                obs, reward, *_ = env.step(episodes.actions[rows[j]])
                if np.float32(reward) != np.float32(rewards[j]):
                    raise SystemExit(f"the replay of seed {seed} diverged at frame {j - lo}: reward {reward:.6f}, "
                                     f"stored {rewards[j]:.6f} (another gymnasium or Box2D than the data's?)")
    finally:
        env.close()
    return out


def conditioned_actions(model, episodes: LatentEpisodes, rows: np.ndarray, target: float | None,
                        batch: int = 512) -> np.ndarray:
    """The model's action at each row's real window, every return-to-go shifted as if asked for `target` (None:
    the data's own)."""
    context = int(model.config.window_length)
    episode_return = episodes.returns_to_go[episodes.row_episode_start]
    out = []
    for lo in range(0, len(rows), batch):
        ends = rows[lo:lo + batch]
        w = episodes.windows(ends, context, as_torch=True)
        if target is not None:
            shift = torch.from_numpy((target - episode_return[ends]).astype(np.float32))
            w["returns_to_go"] = w["returns_to_go"] + shift[:, None, None] * w["mask"][..., None]
        with torch.no_grad():
            out.append(model.act(w).numpy())
    return np.concatenate(out)


def summarise(policy_of_row: np.ndarray, recorded: np.ndarray, expert: np.ndarray,
              acted: dict[str, np.ndarray], specs: dict[int, str]) -> dict:
    """Per behaviour policy: the expert's own distance to the recorded actions, and per condition the DT's
    mean squared distance (over the 3 action dims) to the recorded and to the expert's actions."""
    out = {}
    for p in np.unique(policy_of_row):
        m = policy_of_row == p
        row = {"frames": int(m.sum()), "expert_to_recorded": float(((expert[m] - recorded[m]) ** 2).mean())}
        for cond, a in acted.items():
            row[cond] = {OWN: float(((a[m] - recorded[m]) ** 2).mean()), EXPERT: float(((a[m] - expert[m]) ** 2).mean())}
        out[specs.get(int(p), str(p))] = row
    return out


def table(summary: dict, conditions: list[str]) -> list[str]:
    head = "| behaviour policy | frames | expert vs recorded | " + " | ".join(f"G = {c}" for c in conditions) + " |"
    lines = [head, "|" + "---|" * (3 + len(conditions))]
    for spec, row in summary.items():
        cells = [f"{row[c][OWN]:.3f} / {row[c][EXPERT]:.3f}" for c in conditions]
        lines.append(f"| {spec} | {row['frames']} | {row['expert_to_recorded']:.3f} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("(each cell: the policy's mean squared action distance to the recorded actions / to the expert's)")
    return lines


def figure(summary: dict, targets: list[float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for spec, row in summary.items():
        kind, _, where = spec.partition(":")  # a checkpoint's spec names its folder: its last part is enough
        label = f"{kind}: {Path(where).name}" if "/" in where else spec
        line, = ax.plot(targets, [row[f"{t:g}"][EXPERT] for t in targets], marker="o", label=label)
        ax.axhline(row["data"][EXPERT], color=line.get_color(), linestyle=":", linewidth=1)
    ax.set_xlabel("target return G the DT is conditioned on")
    ax.set_ylabel("mean squared distance to the expert's action")
    ax.set_title("on each behaviour policy's states (dotted: the data's own returns)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def probe(policy: str, dataset: str | None, per_policy: int, targets: list[float], expert: str | None,
          seed: int = 0) -> dict:
    from ldt.data.contracts import read_ldt_meta
    from ldt.data.transitions import step_columns

    model, _ = load_latent_model(policy)
    config = model.config
    source = dataset or (config.dataset or {}).get("repo_id")
    episodes = LatentEpisodes.load(source, use_state=bool(getattr(config, "use_state", False)))
    rewards = step_columns(episodes).reward
    chosen = pick_episodes(episodes, per_policy, seed)
    rows = np.concatenate([np.arange(episodes.episode_starts[e], episodes.episode_ends[e])
                           for p in sorted(chosen) for e in chosen[p]])
    meta = read_ldt_meta(episodes.root)
    spec = expert or best_scripted(meta, episodes)
    labels = expert_labels(episodes, rows, rewards[rows], spec, renderer_of_meta(meta))
    acted = {"data": conditioned_actions(model, episodes, rows, None)}
    acted.update({f"{t:g}": conditioned_actions(model, episodes, rows, t) for t in targets})
    specs = {int(p["index"]): p["spec"] for p in meta.get("policies", [])}
    return {"policy": str(policy), "dataset": str(source), "expert": spec, "targets": targets,
            "episodes": {specs.get(p, str(p)): [int(episodes.episode_index[episodes.episode_starts[e]]) for e in es]
                         for p, es in chosen.items()},
            "summary": summarise(episodes.policy_index[rows], episodes.actions[rows], labels, acted, specs)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", required=True, help="a latent DT checkpoint (folder or Hub id)")
    ap.add_argument("--dataset", help="its latent dataset (default: the one its config.json records)")
    ap.add_argument("--episodes", type=int, default=4, help="episodes of each behaviour policy (default 4)")
    ap.add_argument("--targets", default="0,300,600,900,1200", help="target returns, comma-separated")
    ap.add_argument("--expert", help="a scripted driver's spec (default: the data's best pursuit driver)")
    ap.add_argument("--seed", type=int, default=0, help="which episodes are drawn")
    ap.add_argument("--out", type=Path, help="a folder for probe.json, probe.md and probe.png")
    args = ap.parse_args(argv)
    targets = [float(t) for t in args.targets.split(",") if t.strip()]
    result = probe(args.policy, args.dataset, args.episodes, targets, args.expert, args.seed)
    lines = [f"expert: {result['expert']} (noise and lapses off)", ""] + table(result["summary"], ["data"] + [
        f"{t:g}" for t in targets])
    print("\n".join(lines))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "probe.json").write_text(json.dumps(result, indent=1))
        (args.out / "probe.md").write_text("\n".join(lines) + "\n")
        figure(result["summary"], targets, args.out / "probe.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
