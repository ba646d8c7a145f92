"""The whole pipeline at a preset scale (behaviour policies, data, VAE-GAN, latents, dt / bc, evaluation) and its results.md."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from ldt.cards.datasets import episode_summary, policy_rows
from ldt.data.contracts import read_ldt_meta
from ldt.core.errors import UsageError
from ldt.evaluation.loop import DEFAULT_ENVS_PER_WORKER, EvalConfig, evaluate, plot_returns
from ldt.core.filenames import slug
from ldt.cli.main import main



@dataclass
class Preset:
    behaviour: list[str]          # behaviour policy specs for the dataset
    episodes: int                 # collected episodes, shared among them
    max_steps: int | None         # None: the env's 1000-step limit
    offline: list[str] = field(default_factory=lambda: ["dt", "bc", "bc-mlp"])
    eval_episodes: int = 20
    eval_max_steps: int | None = None
    train_policies: list[str] = field(default_factory=list)  # online policies trained first, as in the paper
    policy_args: list[str] = field(default_factory=list)     # `ldt train-policy` arguments for them
    stage_preset: str = "cpu"     # the preset name passed to train-vae / train / train-policy
    vae_steps: int | None = None  # None: the verb's preset decides
    offline_steps: int | None = None


CPU_PPO_TIMESTEPS = 24_000
# The behaviour mixture of `cpu` spans the paper's range with scripted drivers (cheap on 2 cores): the
# best near the paper's best PPO-LSTM (~550), down to poor. Skill -> return is measured in the README.
PRESETS: dict[str, Preset] = {
    "tiny": Preset(behaviour=["pursuit:skill=1", "pursuit:skill=0.3", "random"], episodes=8, max_steps=60,
                   eval_episodes=2, eval_max_steps=60, stage_preset="tiny", train_policies=["ppo"],
                   policy_args=["--preset", "cpu", "--timesteps", "128", "--n-envs", "1", "--n-steps", "64",
                                "--batch-size", "32", "--eval-episodes", "0", "--episode-steps", "100"]),
    # PPO is bounded by timesteps, not minutes, so the same command gives the same data (24k decisions took
    # ~4.5 min at the ~90 decisions/s of a quiet 2-core machine; the old 8-minute limit gave 78 ± 104 and 7 ± 58)
    "cpu": Preset(behaviour=["pursuit:skill=0.7", "pursuit:skill=0.5", "pursuit:skill=0.3", "random"],
                  episodes=60, max_steps=None, eval_episodes=20, stage_preset="cpu", train_policies=["ppo"],
                  policy_args=["--preset", "cpu", "--timesteps", str(CPU_PPO_TIMESTEPS), "--eval-episodes", "0"]),
    # the second mixture: the same, plus the best scripted driver (pursuit:skill=1, ~860), 72 episodes
    "cpu-best": Preset(behaviour=["pursuit:skill=1", "pursuit:skill=0.7", "pursuit:skill=0.5", "pursuit:skill=0.3",
                                  "random"],
                       episodes=72, max_steps=None, eval_episodes=20, stage_preset="cpu", train_policies=["ppo"],
                       policy_args=["--preset", "cpu", "--timesteps", str(CPU_PPO_TIMESTEPS),
                                    "--eval-episodes", "0"]),
    "paper": Preset(behaviour=[], episodes=303, max_steps=None, eval_episodes=50,
                    train_policies=["ppo-lstm", "ppo-lstm", "ppo", "ppo"], stage_preset="paper",
                    policy_args=["--preset", "paper"]),
}
EVAL_SEED = 777_000_001  # eval seeds are drawn from here and checked disjoint from the dataset's


class Stages:
    """OUT/reproduce.json: which stages finished, so a rerun skips them."""

    def __init__(self, out: Path, preset: str):
        self.path = out / "reproduce.json"
        self.state = json.loads(self.path.read_text()) if self.path.exists() else {"preset": preset, "done": {}}
        if self.state["preset"] != preset:
            raise UsageError(f"{out} holds a '{self.state['preset']}' reproduction; use another --out for '{preset}'")

    def done(self, name: str) -> bool:
        return name in self.state["done"]

    def mark(self, name: str, seconds: float) -> None:
        self.state["done"][name] = {"seconds": round(seconds, 1)}
        self.path.write_text(json.dumps(self.state, indent=2) + "\n")


def run_stage(stages: Stages, name: str, argv: list[str]) -> None:
    if stages.done(name):
        print(f"[reproduce] {name}: done in an earlier run, skipped")
        return
    print(f"[reproduce] {name}: ldt {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    rc = main(argv)
    if rc != 0:
        raise UsageError(f"stage {name} failed (exit {rc}): ldt {' '.join(argv)}")
    stages.mark(name, time.perf_counter() - t0)


def torch_flags(args) -> list[str]:
    """--threads and --precision for the torch stages (a precision only when given: each verb's own default)."""
    precision = getattr(args, "precision", None)
    return ["--threads", str(args.threads), *(["--precision", precision] if precision else [])]


def train_policies(stages: "Stages", preset: Preset, out: Path, threads: int = 1) -> list[str]:
    """The paper's online behaviour policies (`train-policy`), as behaviour specs; `threads`: reproduce's --threads,
    which the PPO stage takes too (its thread count decides how its sums round, so the data it collects)."""
    specs = []
    for k, algo in enumerate(preset.train_policies):
        ckpt = out / f"{algo}-{k}"
        if ckpt.exists():  # a resumed run keeps its saved settings; only the time budget is given again
            pa = preset.policy_args
            budget = pa[pa.index("--time-limit-min"):][:2] if "--time-limit-min" in pa else []
            argv = ["train-policy", algo, "--out", str(ckpt), "--resume", *budget]
        else:
            argv = ["train-policy", algo, "--out", str(ckpt), *preset.policy_args, "--seed", str(k),
                    "--threads", str(threads)]
        run_stage(stages, f"train-policy-{k}", argv)
        specs.append(f"{algo}:{ckpt}")
    return specs


def data_stages(stages: "Stages", preset: Preset, args, out: Path, behaviour: list[str]) -> Path:
    """collect -> train-vae -> encode; returns the latent dataset's folder."""
    raw, vae, latent = out / "raw", out / "vae", out / "latent"
    episodes = args.episodes or preset.episodes
    argv = ["collect", *sum((["--behaviour", s] for s in behaviour), []), "--episodes", str(episodes),
            "--out", str(raw), "--workers", str(args.workers), "--seed", "0",
            "--repo-id", f"local/ldt-{args.preset}-raw"]
    if preset.max_steps:
        argv += ["--max-steps", str(preset.max_steps)]
    run_stage(stages, "collect", argv + (["--resume"] if raw.exists() else []))
    argv = ["train-vae", "--dataset", str(raw), "--out", str(vae), "--preset", preset.stage_preset,
            *torch_flags(args)]
    if preset.vae_steps:
        argv += ["--steps", str(preset.vae_steps)]
    run_stage(stages, "train-vae", argv + (["--resume"] if vae.exists() else []))
    if not stages.done("encode") and latent.exists():
        stages.mark("encode", 0.0)  # encode renames a finished dataset into place: it exists only whole
    run_stage(stages, "encode", ["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(latent),
                                  "--repo-id", f"local/ldt-{args.preset}-latent", *torch_flags(args)])
    return latent


def eval_rows(stages: "Stages", preset: Preset, args, out: Path, rows: list[tuple[str, str, str]]) -> None:
    """One `eval/NAME.json` per row (behaviour and offline policies), on seeds none of the dataset's."""
    (out / "eval").mkdir(exist_ok=True)
    dataset_seeds = {e["seed"] for e in episode_summary(out / "raw")}
    for spec, kind, name in rows:
        res_path = out / "eval" / f"{slug(name)}.json"
        if res_path.exists():
            continue
        t0 = time.perf_counter()
        _eval_row(spec, res_path, args.eval_episodes or preset.eval_episodes, preset.eval_max_steps, args.workers,
                  dataset_seeds, precision=getattr(args, "precision", None) or "auto",
                  envs_per_worker=getattr(args, "envs_per_worker", None))
        stages.mark(f"eval:{name}", time.perf_counter() - t0)  # timing only: the row's JSON decides skipping


def _eval_row(spec: str, res_path: Path, episodes: int, max_steps: int | None, workers: int,
              dataset_seeds: set[int], precision: str = "auto", envs_per_worker: int | None = None) -> None:
    print(f"[reproduce] eval {spec}", flush=True)
    res = evaluate(EvalConfig(policy=spec, episodes=episodes, seed=EVAL_SEED, workers=workers,
                              max_steps=max_steps, exclude_seeds=dataset_seeds, precision=precision,
                              envs_per_worker=envs_per_worker or DEFAULT_ENVS_PER_WORKER))
    tmp = res_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    tmp.replace(res_path)
    plot_returns(res_path.with_suffix(".png"), res["returns"], f"{Path(spec).name} ({episodes} episodes)")


def _dataset_table(out: Path) -> list[dict]:
    return policy_rows(episode_summary(out / "raw"), read_ldt_meta(out / "raw")["policies"])


def plot_all_returns(out: Path, results: list[tuple[str, dict]]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.45 * len(results)))
    labels = [name for name, _ in results]
    ax.boxplot([r["returns"] for _, r in results], orientation="horizontal", tick_labels=labels)
    ax.set_xlabel("episode return")
    ax.set_title("evaluation returns per policy")
    fig.tight_layout()
    path = out / "returns.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_results(out: Path, rows, behaviour: list[str], preset: str, seconds: float) -> None:
    results = []
    for spec, kind, name in rows:
        res = json.loads((out / "eval" / f"{slug(name)}.json").read_text())
        results.append((name, kind, res))
    plot_all_returns(out, [(n, r) for n, _, r in results])
    lines = [f"# ldt reproduction, preset `{preset}`", "",
             "Evaluation in CarRacing-v3 over seeds disjoint from every seed of the training data "
             "(the paper's Table 3):", "",
             "| policy | kind | episode return (mean ± std) | episodes |", "|---|---|---|---|"]
    for name, kind, res in results:
        extra = f" (target return {res['target_return']:.0f})" if "target_return" in res else ""
        lines.append(f"| {name}{extra} | {kind} | {res['mean']:.2f} ± {res['std']:.2f} | {res['episodes']} |")
    lines += ["", "Behaviour data the offline policies learned from (`raw/`):", "",
              "| index | policy | episodes | frames | return (mean ± std) |", "|---|---|---|---|---|"]
    for r in _dataset_table(out):
        lines.append(f"| {r['index']} | `{r['spec']}` | {r['episodes']} | {r['frames']} | "
                     f"{r['mean']:.1f} ± {r['std']:.1f} |")
    figs = [("returns.png", "evaluation returns")]
    for rel, what in [("vae/fig4_reconstructions.png", "VAE-GAN reconstructions of holdout frames"),
                      ("vae/fig5_prior_samples.png", "samples from the VAE-GAN prior"),
                      ("dt/learning_curve.png", "DT learning curve"), ("bc/learning_curve.png", "BC learning curve"),
                      ("bc-mlp/learning_curve.png", "BC-MLP learning curve")]:
        if (out / rel).exists():
            figs.append((rel, what))
    vae_metrics = out / "vae" / "metrics.json"
    if vae_metrics.exists():
        m = json.loads(vae_metrics.read_text()).get("holdout", {})
        psnr, ssim = m.get("psnr"), m.get("ssim")
        if psnr is not None:
            lines += ["", f"VAE-GAN holdout PSNR {psnr:.2f} dB, SSIM {ssim:.3f} on the 64×64 grayscale input."]
    lines += ["", "## Figures", ""] + [f"![{what}]({rel})" for rel, what in figs]
    lines += ["", f"Total time: {seconds / 60:.1f} min (this run; stages done earlier not counted)."]
    (out / "results.md").write_text("\n".join(lines) + "\n")
