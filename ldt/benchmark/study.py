"""`ldt benchmark --preset paper-data`: the paper-scale study as resumable cells.

    ldt benchmark --preset paper-data --out runs/paper-data              # everything, resumable
    ldt benchmark --preset paper-data --out runs/paper-data --estimate   # CPU-hours from measured costs, runs nothing

The same behaviour mixture as the `cpu` preset (pursuit drivers of skill 0.7 / 0.5 / 0.3, random, a short PPO),
collected at the paper's 303 episodes; the data-scaling points are its first 60 and 150 episodes (`ldt split`:
collect assigns policies round-robin and draws seeds as a growing list, so episode i is the same episode in every
size, and each prefix holds the same mixture). One VAE-GAN, trained on the 303 episodes' frames, encodes every
size: the curve then varies the policy learner's data only.

Protocol, per method x data size x training seed (every cell resumable, its CPU-seconds recorded):
`train` keeps log-spaced snapshots (`--snapshots`), `select` scores them on validation seeds (`ldt
select-checkpoint`, the fast renderer) and keeps the best as RUN/selected (the last one if the curve still rises:
validation.json says so); a return-conditioned DT then picks its target return on the same validation seeds
(`ldt select-target`); `eval` tests RUN/selected on the test seeds, which every row and every behaviour policy
shares, so differences to the best behaviour policy are paired by seed. No choice reads a test seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ldt.benchmark.cells import Cell, cell_slug


SIZES = (60, 150, 303)
FULL = 303
K = 20  # the transformers' window: the peers' stack of latents


@dataclass(frozen=True)
class StudyMethod:
    """One row: `ldt train MODEL FLAGS` for `steps` updates at `batch_size`, at the listed data sizes."""

    name: str
    model: str
    flags: tuple[str, ...] = ()
    batch_size: int = 64
    steps: int = 4000
    seeds: int = 3
    sizes: tuple[int, ...] = ()  # episode counts it runs at; () = the study's full size only
    scaling_seeds: int | None = None  # training seeds at the smaller sizes (default: `seeds`)
    relabelled: bool = False     # trains on the QDT-relabelled column's derivative dataset of its size
    conditioned: bool = False    # picks its target return on validation seeds after the checkpoint
    trainer: str = "ldt"         # "lerobot": `ldt train-lerobot MODEL` on the raw frames the latents came from
    side: bool = False           # a one-seed side question: runs after the table and the data-scaling points
    more_tests: bool = False     # also tested on the study's `more_test_episodes` (a headline row: a tighter CI)


@dataclass
class StudyPreset:
    data_preset: str = "cpu"
    episodes: int = FULL
    methods: list[StudyMethod] = field(default_factory=list)
    snapshots: int = 4
    val_episodes: int = 4
    val_renderer: str = "fast"
    test_episodes: int = 30      # per training seed, the same seeds for every row
    scaling_test_episodes: int = 15
    train_flags: tuple[str, ...] = ("--precision", "bf16")  # DT-family autocast (AMX); peers ignore it
    select_fractions: tuple[float, ...] = (0.8, 1.0, 1.2, 1.4)
    relabel_flags: tuple[str, ...] = ()
    max_steps: int | None = None  # cut every validation and test episode at T steps (the tiny study only)
    # more test episodes for the `more_tests` rows and every behaviour row, on a second draw of test seeds
    # (base: the test seed + 1), pooled with the first in the paired differences: they narrow the headline's CIs
    more_test_episodes: int = 0
    train_preset: str = "cpu"

    def more_tests_at(self, m: StudyMethod, size: int) -> bool:
        """Whether the (method, size) runs are also tested on the second draw (the full size's headline rows)."""
        return m.more_tests and bool(self.more_test_episodes) and size == self.episodes

    def sizes_of(self, m: StudyMethod) -> tuple[int, ...]:
        return m.sizes or (self.episodes,)

    def seeds_at(self, m: StudyMethod, size: int) -> int:
        return m.seeds if size == self.episodes or m.scaling_seeds is None else m.scaling_seeds

    def sizes(self) -> list[int]:
        return sorted({s for m in self.methods for s in self.sizes_of(m)})


# Budgets (CPU-seconds per update measured by scripts/study_costs.py, docs/results/paper_data/): the DT family
# 3,000 updates x 64 under bf16 autocast (~0.15 s each); the K = 20 peers 4,000 x 256 (IQL ~0.17 s, TD3+BC ~0.12 s:
# the 5,120-wide first layer), CQL 2,000 (~1.3 s: its sampled actions through 5,120-wide critics); BC-MLP
# 8,000 x 64 (~0.07 s). 10^5 peer updates (CORL's scale) would be ~5 CPU-h per run here: not affordable.
DT_STEPS, PEER_STEPS, CQL_STEPS, MLP_STEPS, ACT_STEPS, ACT_BATCH = 3000, 4000, 2000, 8000, 4000, 16
LONG_DT_STEPS = 24000
_DT = dict(batch_size=64, steps=DT_STEPS)
_Q = dict(batch_size=256, steps=PEER_STEPS)
_HIST = ("--context", str(K))
PAPER_DATA = StudyPreset(more_test_episodes=50, methods=[
    StudyMethod("dt", "dt", sizes=SIZES, conditioned=True, more_tests=True, **_DT),
    # the QDT-relabelled DT, the best DT variant of the 60-episode `cpu` table; at 303 episodes the best on
    # validation was dt-10% (its selected checkpoints' validation mean over 3 seeds 838, dt-qdt's 619, dt's 623),
    # so dt-10% carries the curve instead (changed before either had run at 60 or 150 episodes)
    StudyMethod("dt-qdt", "dt", ("--rtg-column", "return_to_go_qdt"), relabelled=True, conditioned=True, **_DT),
    StudyMethod("bc", "bc", sizes=SIZES, more_tests=True, **_DT),
    StudyMethod("bc-10%", "bc", ("--top-percent", "10"), sizes=SIZES, more_tests=True, **_DT),
    # the DT on filtered BC's data (its top 10% of episodes by return), return-conditioned as the DT is: does the
    # conditioning add anything to the filtering? The best DT variant at 303 episodes: it carries the curve
    StudyMethod("dt-10%", "dt", ("--top-percent", "10"), sizes=SIZES, conditioned=True, more_tests=True, **_DT),
    # the two best peers of the 60-episode `cpu` table (td3bc, iql), chosen before this study, get the curve
    # (2 training seeds at 60 and 150 episodes, 3 at 303)
    StudyMethod("td3bc-k20", "td3bc", _HIST, sizes=SIZES, scaling_seeds=2, **_Q),
    StudyMethod("iql-k20", "iql", _HIST, sizes=SIZES, scaling_seeds=2, **_Q),
    StudyMethod("bc-mlp-k20", "bc-mlp", ("--stack", str(K)), batch_size=64, steps=MLP_STEPS),
    # the DT at 8x the updates (24,000 x 64: ~5 passes over the 303k frames, half the paper's ~10 epochs), one
    # training seed: do more updates close the gap to filtered BC (each of its top-10% frames seen 3-6 times, each
    # of the DT's 0.63 times at 3,000 updates)?
    StudyMethod("dt-24k", "dt", conditioned=True, batch_size=64, steps=LONG_DT_STEPS, seeds=1,
                more_tests=True),
    # LeRobot's ACT on the raw 96x96 frames and observation.state (ldt train-lerobot's `cpu` size, its ResNet-18
    # from scratch): ~0.74 CPU-s per batch-16 update, so 4,000 x 16 (64k samples, a third of the DT's) already
    # costs ~7x the DT's training CPU; a LeRobot user's own choice against the latent rows, 303 episodes only
    StudyMethod("act", "act", trainer="lerobot", batch_size=ACT_BATCH, steps=ACT_STEPS, more_tests=True),
    StudyMethod("cql-k20", "cql", _HIST, batch_size=256, steps=CQL_STEPS, seeds=1, side=True),
    # what the history changes: the same peers on the current latent only, one training seed
    StudyMethod("td3bc-k1", "td3bc", seeds=1, side=True, **_Q),
    StudyMethod("iql-k1", "iql", seeds=1, side=True, **_Q),
    StudyMethod("cql-k1", "cql", batch_size=256, steps=CQL_STEPS, seeds=1, side=True),
    StudyMethod("bc-mlp-k1", "bc-mlp", batch_size=64, steps=MLP_STEPS, seeds=1, side=True),
])
# the same cells on a few short episodes, for CI: every stage of the study runs, in about a minute
STUDY_TINY = StudyPreset(data_preset="tiny", episodes=8, snapshots=2, val_episodes=1, test_episodes=3,
                         scaling_test_episodes=2, max_steps=30, train_preset="tiny", train_flags=(),
                         select_fractions=(0.5, 1.0), more_test_episodes=2, methods=[
    StudyMethod("dt", "dt", sizes=(4, 8), conditioned=True, batch_size=16, steps=6, seeds=1, more_tests=True),
    StudyMethod("iql-k3", "iql", ("--context", "3"), batch_size=32, steps=8, seeds=1),
])
# What the history changes, answered on one dataset: each peer at K = 20 and K = 1, one training seed, the
# paper-data budgets and test seeds. paper-data's own K = 1 rows pair with its K = 20 rows, but only on a CPU that
# remakes its data bit for bit (check_same_cpu); this preset makes its own data, so it runs on any machine: a K = 1
# row on other data paired with paper-data's K = 20 rows would compare two VAE-GANs, not two inputs.
# fp32: these rows are peers (d3rlpy ignores --precision; BC-MLP would run emulated bf16 ~3x slower on a CPU
# without native bf16), and each pair is compared only within itself. TD3+BC and IQL, the curve's peers, first;
# TD3+BC at 3 training seeds (on seed 0 alone its +81 had a CI of +-116, the one pair that did not resolve), the
# others at one (a row is reported once every seed of it is tested: more seeds here hide it until they run).
HISTORY_SEEDS = 3
PAPER_HISTORY = StudyPreset(train_flags=(), methods=[
    StudyMethod("td3bc-k20", "td3bc", _HIST, seeds=HISTORY_SEEDS, **_Q),
    StudyMethod("td3bc-k1", "td3bc", seeds=HISTORY_SEEDS, **_Q),
    StudyMethod("iql-k20", "iql", _HIST, seeds=1, **_Q),
    StudyMethod("iql-k1", "iql", seeds=1, **_Q),
    StudyMethod("bc-mlp-k20", "bc-mlp", ("--stack", str(K)), batch_size=64, steps=MLP_STEPS, seeds=1),
    StudyMethod("bc-mlp-k1", "bc-mlp", batch_size=64, steps=MLP_STEPS, seeds=1),
    # CQL at half paper-data's 2,000 updates (~1.3 CPU-s each at K = 20: 2,000 would not fit the session that ran
    # this); both of its rows alike, so the pair still isolates the input
    StudyMethod("cql-k20", "cql", _HIST, batch_size=256, steps=CQL_STEPS // 2, seeds=1),
    StudyMethod("cql-k1", "cql", batch_size=256, steps=CQL_STEPS // 2, seeds=1),
])
STUDIES = {"paper-data": PAPER_DATA, "paper-history": PAPER_HISTORY, "study-tiny": STUDY_TINY}


def run_dir(out: Path, m: StudyMethod, size: int, seed: int) -> Path:
    return out / "runs" / f"e{size}" / m.name / f"seed{seed}"


def eval_path(out: Path, m: StudyMethod, size: int, seed: int) -> Path:
    return out / "eval" / f"e{size}" / m.name / f"seed{seed}.json"


def behaviour_path(out: Path, spec: str) -> Path:
    return out / "eval" / "behaviour" / f"{cell_slug(spec)}.json"


def more_test_seed(test_seed: int) -> int:
    """The base of the second draw of test seeds (`more_test_episodes`)."""
    return test_seed + 1


def more_path(path: Path, out: Path) -> Path:
    """Where the `more_test_episodes` of an eval_path / behaviour_path go: the same place under OUT/eval-more."""
    return out / "eval-more" / path.relative_to(out / "eval")


def _eval_cell(cell_id: str, policy: str, episodes: int, seed: int, dest: Path, study: StudyPreset,
               deps: tuple[str, ...] = (), weight: float = 0.4) -> Cell:
    """`ldt eval` of one policy on `episodes` test seeds from `seed`, its JSON at `dest`."""
    cut = ["--max-steps", str(study.max_steps)] if study.max_steps else []
    return Cell(cell_id, ["eval", "--policy", policy, "--episodes", str(episodes), "--seed", str(seed),
                          "--workers", "1", "--force", *cut, "--out", str(dest)], deps=deps, weight=weight)


def data_cells(out: Path, study: StudyPreset, workers: int):
    return [Cell("data", ["reproduce", "--preset", study.data_preset, "--out", str(out / "data"), "--data-only",
                          "--episodes", str(study.episodes), "--workers", str(workers), "--threads", "1"])]


def dataset_of(out: Path, size: int, relabelled: bool, full: int, latent: Path) -> Path:
    """The latent dataset a cell trains on: the full one, its first `size` episodes, or their QDT relabelling."""
    base = latent if size == full else out / "subsets" / f"e{size}" / f"e{size}"
    return out / "relabelled" / f"e{size}" if relabelled else base


def _data_prep_cells(out: Path, study: StudyPreset, latent: Path) -> list:
    cells = []
    for size in study.sizes():
        if size != study.episodes:
            cells.append(Cell(f"subset/e{size}", ["split", str(latent), "--out", str(out / "subsets" / f"e{size}"),
                                                  "--split", f"e{size}=0-{size - 1}"],
                              output=out / "subsets" / f"e{size}", weight=float("inf")))
        if any(m.relabelled and size in study.sizes_of(m) for m in study.methods):
            deps = () if size == study.episodes else (f"subset/e{size}",)
            src = dataset_of(out, size, False, study.episodes, latent)
            cells.append(Cell(f"relabel/e{size}", ["relabel", "--dataset", str(src), "--out",
                                                   str(out / "relabelled" / f"e{size}"), "--column",
                                                   "return_to_go_qdt", "--seed", "0", *study.relabel_flags],
                              deps=deps, output=out / "relabelled" / f"e{size}", weight=float("inf")))
    return cells


def _method_cells(out: Path, study: StudyPreset, m: StudyMethod, size: int, seed: int, facts: dict,
                  test_seed: int, latent: Path) -> list:
    """train -> select (-> target) -> eval of one method at one data size and training seed."""
    tag = f"{m.name}/e{size}/seed{seed}"
    run = run_dir(out, m, size, seed)
    data = dataset_of(out, size, m.relabelled, study.episodes, latent)
    deps = tuple(d for d in ((f"relabel/e{size}",) if m.relabelled else ())
                 + ((f"subset/e{size}",) if size != study.episodes and not m.relabelled else ()))
    flags = study.train_flags if m.model in ("dt", "bc", "bc-mlp") else ()
    cut = ["--max-steps", str(study.max_steps)] if study.max_steps else []
    lerobot = m.trainer == "lerobot"
    if m.side and m.more_tests:  # the `more/` chunk runs before the side questions' chains
        raise ValueError(f"{m.name}: a side question gets no second draw of tests (more_tests)")
    if lerobot and size != study.episodes:  # the raw frames exist at the full size only (subsets are latent)
        raise ValueError(f"{m.name}: a LeRobot row runs at the study's full size only, not {size} episodes")
    verb, data = (["train-lerobot", m.model], Path(facts["raw"])) if lerobot else (["train", m.model], data)
    train = Cell(f"train/{tag}", [*verb, "--dataset", str(data), "--out", str(run), "--preset", study.train_preset,
                                  "--steps", str(m.steps), "--batch-size", str(m.batch_size), "--seed", str(seed),
                                  "--snapshots", str(study.snapshots), "--threads", "1", *flags, *m.flags],
                 deps=deps, output=run, resume_flag=True, weight=float(m.steps * m.batch_size))
    select = Cell(f"select/{tag}", ["select-checkpoint", "--policy", str(run), "--episodes", str(study.val_episodes),
                                    "--renderer", study.val_renderer, *cut], deps=(train.id,), weight=0.5)
    cells = [train, select]
    ready = select.id
    if m.conditioned:
        targets = ",".join(f"{round(f * facts['best_return'], 1):g}" for f in study.select_fractions)
        cells.append(Cell(f"target/{tag}", ["select-target", "--policy", str(run / "selected"), "--candidates",
                                            targets, "--episodes", str(study.val_episodes), "--renderer",
                                            study.val_renderer, *cut], deps=(select.id,), weight=0.5))
        ready = cells[-1].id
    episodes = study.test_episodes if size == study.episodes else study.scaling_test_episodes
    policy = f"lerobot:{run / 'selected'}" if lerobot else str(run / "selected")
    dest = eval_path(out, m, size, seed)
    cells.append(_eval_cell(f"eval/{tag}", policy, episodes, test_seed, dest, study, deps=(ready,)))
    if study.more_tests_at(m, size):
        cells.append(_eval_cell(f"more/{tag}", policy, study.more_test_episodes, more_test_seed(test_seed),
                                more_path(dest, out), study, deps=(ready,)))
    return cells


def plan_study(out: Path, study: StudyPreset, facts: dict, latent: Path, test_seed: int) -> list:
    """Every cell after the data: subsets, relabellings, behaviour evals, and each method's chain."""
    cells = _data_prep_cells(out, study, latent)
    for spec in facts["behaviour"]:
        dest = behaviour_path(out, spec)
        cells.append(_eval_cell(f"eval/behaviour/{spec}", spec, study.test_episodes, test_seed, dest, study,
                                weight=0.3))
        if study.more_test_episodes:  # every behaviour row: which one is best is known only once they ran
            cells.append(_eval_cell(f"more/behaviour/{spec}", spec, study.more_test_episodes,
                                    more_test_seed(test_seed), more_path(dest, out), study,
                                    weight=0.45))  # first in its wave: every row's 80-seed pairing needs them
    for m in study.methods:
        for size in study.sizes_of(m):
            for seed in range(study.seeds_at(m, size)):
                cells += _method_cells(out, study, m, size, seed, facts, test_seed, latent)
    return cells


EPISODE_STEPS = 1000  # CarRacing's time limit: the estimate's episode length (an upper bound: some end earlier)


def cost_key(m: StudyMethod) -> str:
    """The row of scripts/study_costs.py's measurements a method's updates cost like."""
    if m.model in ("dt", "bc"):
        return f"{m.model}-bf16"
    if m.trainer == "lerobot":
        return f"{m.model}-b{m.batch_size}"
    stacked = "--context" in m.flags or "--stack" in m.flags
    return f"{m.model}-k20" if stacked else f"{m.model}-k1"


def cell_estimates(study: StudyPreset, costs: dict, behaviour: list[str] = ()) -> dict[str, float]:
    """Estimated CPU-seconds of every method cell, by cell id (train/, select/, target/, eval/ METHOD/eSIZE/seedS),
    from measured per-update / per-env-step costs (scripts/study_costs.py's JSON).

    Training: updates x CPU-s per update of the method's row (`cost_key`: bf16 for the DT family, the peers at
    their K; a row not measured is costed as its K = 20 form, an upper bound). Evaluation: episodes x 1000 steps
    (an upper bound: some episodes end earlier) x CPU-s per env step, the fast renderer for validation, exact for
    tests.
    """
    per_update, per_step = costs["train_cpu_s_per_update"], costs["eval_cpu_s_per_step"]
    val = study.val_episodes * _length(study) * per_step[f"dt-{study.val_renderer}"]
    out = {}
    for m in study.methods:
        key = cost_key(m)
        update = per_update.get(key, per_update.get(key.replace("-k1", "-k20"), 0.0))
        for size in study.sizes_of(m):
            episodes = study.test_episodes if size == study.episodes else study.scaling_test_episodes
            for seed in range(study.seeds_at(m, size)):
                tag = f"{m.name}/e{size}/seed{seed}"
                out[f"train/{tag}"] = m.steps * update
                out[f"select/{tag}"] = study.snapshots * val
                if m.conditioned:
                    out[f"target/{tag}"] = len(study.select_fractions) * val
                out[f"eval/{tag}"] = episodes * _length(study) * per_step["dt-exact"]
                if study.more_tests_at(m, size):
                    out[f"more/{tag}"] = study.more_test_episodes * _length(study) * per_step["dt-exact"]
    for spec in behaviour:  # the behaviour rows: the same test episodes (a scripted driver costs less than a DT)
        out[f"eval/behaviour/{spec}"] = study.test_episodes * _length(study) * per_step["dt-exact"]
        if study.more_test_episodes:
            out[f"more/behaviour/{spec}"] = study.more_test_episodes * _length(study) * per_step["dt-exact"]
    return out


def _length(study: StudyPreset) -> int:
    return min(study.max_steps or EPISODE_STEPS, EPISODE_STEPS)


def estimate(study: StudyPreset, costs: dict, behaviour: int = 5) -> dict:
    """CPU-seconds by stage (`cell_estimates` summed), the behaviour rows and the data stage (`data_cpu_s`, measured)."""
    cells = cell_estimates(study, costs, [f"behaviour-{i}" for i in range(behaviour)])
    parts = {k: sum(v for c, v in cells.items() if c.startswith(f"{p}/") and "/behaviour/" not in c)
             for k, p in (("train", "train"), ("select", "select"), ("target", "target"), ("test", "eval"),
                          ("more tests", "more"))}
    parts["behaviour"] = sum(v for c, v in cells.items() if "/behaviour/" in c)
    parts["data"] = float(costs.get("data_cpu_s", 0.0))
    runs = sum(1 for c in cells if c.startswith("train/"))
    return {"runs": runs, "cpu_s": {k: round(v) for k, v in parts.items()}, "total_cpu_h": sum(parts.values()) / 3600}


__all__ = ["StudyMethod", "StudyPreset", "PAPER_DATA", "PAPER_HISTORY", "STUDIES", "plan_study", "data_cells", "run_dir", "estimate",
           "eval_path", "behaviour_path", "dataset_of", "SIZES", "cell_estimates", "more_path", "more_test_seed"]
