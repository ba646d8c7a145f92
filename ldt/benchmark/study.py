"""A study for `ldt benchmark --preset FILE.toml`: its preset read from a file, its plan as resumable cells, its
CPU-seconds estimate (study_run runs it, study_report writes its results.md).

A study is a configuration, not code: each one is a `preset.toml` under the source checkout's `experiments/`
(`experiments/README.md`: the format; each study's README.md: why its choices). `--preset NAME` finds
`experiments/NAME/preset.toml` there (`-` as `_`); an installed ldt has no `experiments/`, so name the file.

Protocol, per method x data size x training seed (every cell resumable, its CPU-seconds recorded):
`train` keeps log-spaced snapshots (`--snapshots`), `select` scores them on validation seeds (`ldt
select-checkpoint`) and keeps the best as RUN/selected (the last one if the curve still rises: validation.json
says so); a return-conditioned row then picks its target return on the same validation seeds (`ldt
select-target`); `eval` tests RUN/selected on the test seeds, which every row and every behaviour policy shares,
so differences to the best behaviour policy are paired by seed. No choice reads a test seed. The smaller sizes
are the data's first episodes (`ldt split`), encoded by the full size's VAE-GAN.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from ldt.benchmark.cells import Cell, cell_slug
from ldt.benchmark.imagination import (StudyImagination, check_imaginations, imagination_cells, imagination_estimates,
                                      imagined_flags, uses_world)
from ldt.benchmark.presets import PRESETS
from ldt.core.errors import ConfigError, UsageError

# a source checkout's studies; not package data (an installed ldt is given the file)
EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@dataclass(frozen=True)
class StudyMethod:
    """One row: `ldt train MODEL FLAGS` for `steps` updates at `batch_size`, at the listed data sizes."""

    name: str
    model: str
    batch_size: int
    steps: int
    seeds: int                   # training seeds at the full size
    flags: tuple[str, ...] = ()
    sizes: tuple[int, ...] = ()  # episode counts it runs at; () = the study's full size only
    scaling_seeds: int | None = None  # training seeds at the smaller sizes (default: `seeds`)
    relabelled: bool = False     # trains on the QDT-relabelled column's derivative dataset of its size
    conditioned: bool = False    # picks its target return on validation seeds after the checkpoint
    trainer: str = "ldt"         # "lerobot": `ldt train-lerobot MODEL` on the raw frames the latents came from
    side: bool = False           # a one-seed side question: runs after the table and the data-scaling points
    more_tests: bool = False     # also tested on the study's `more_test_episodes` (a headline row: a tighter CI)
    curve_tests: bool = False    # every snapshot also tested on the first `curve_test_episodes` test seeds
    imagined: str = ""           # also learns from this imagination's dreams (ldt.benchmark.imagination)
    imagined_fraction: float = 0.25  # of each batch's windows


@dataclass
class StudyPreset:
    """A study; a field without a default must be given by its file (a budget is never taken from code)."""

    name: str                    # results.md's title and OUT/benchmark.json's "preset": file and name resume alike
    data_preset: str             # `ldt reproduce --preset` of the data cell
    episodes: int                # the full size
    train_preset: str
    train_flags: tuple[str, ...]  # the DT family's only (dt, bc, bc-mlp): the peers ignore --precision
    snapshots: int
    val_episodes: int
    val_renderer: str
    select_fractions: tuple[float, ...]
    test_episodes: int           # per training seed, the same seeds for every row
    scaling_test_episodes: int   # the same at the smaller sizes
    methods: list[StudyMethod] = field(default_factory=list)
    relabel_flags: tuple[str, ...] = ()
    max_steps: int | None = None  # cut every validation and test episode at T steps
    # more test episodes for the `more_tests` rows and every behaviour row, on a second draw of test seeds
    # (base: the test seed + 1), pooled with the first in the paired differences: they narrow the headline's CIs
    more_test_episodes: int = 0
    versus: tuple[str, ...] = ()  # rows every row is paired against in results.md (beside any LeRobot row)
    test_seed: int | None = None  # the test draw's seed base (default: `ldt benchmark --test-seed`)
    curve_test_episodes: int = 0  # a `curve_tests` row's every snapshot on this many of the test seeds (reported only)
    preregistration: str = ""     # a file beside the preset (ldt.benchmark.preregistration): the confirmatory contrasts
    world_model_flags: tuple[str, ...] = ()  # `ldt train-world-model`'s: the imaginations' and mopo rows' world model
    imaginations: list[StudyImagination] = field(default_factory=list)
    # the seed paper's Table 3 beside these rows (ldt.benchmark.paper_table): its DT's, its BC's, then filtered rows
    paper_table: tuple[str, ...] = ()
    settings_sha256: str = ""     # (not a key) the file's settings as parsed: what a preregistration pins

    def more_tests_at(self, m: StudyMethod, size: int) -> bool:
        """Whether the (method, size) runs are also tested on the second draw (the full size's headline rows)."""
        return m.more_tests and bool(self.more_test_episodes) and size == self.episodes

    def sizes_of(self, m: StudyMethod) -> tuple[int, ...]:
        return m.sizes or (self.episodes,)

    def seeds_at(self, m: StudyMethod, size: int) -> int:
        return m.seeds if size == self.episodes or m.scaling_seeds is None else m.scaling_seeds

    def sizes(self) -> list[int]:
        return sorted({s for m in self.methods for s in self.sizes_of(m)})


# ---- a study's file ------------------------------------------------------------------------------
CHOICES = {"val_renderer": ("exact", "fast"), "trainer": ("ldt", "lerobot")}
MAY_BE_ZERO = {"more_test_episodes", "curve_test_episodes", "seed"}  # every other count is at least 1
# keys that plan no cell (a file beside the preset; a report's layout): adding one keeps a study's settings
UNPINNED = ("preregistration", "paper_table")
_KINDS = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


def find_study(spec: str) -> StudyPreset:
    """`--preset`'s study: a `.toml` file, or a study's name in a source checkout (experiments/NAME/preset.toml)."""
    if spec.endswith(".toml"):
        return load_study(Path(spec))
    path = EXPERIMENTS / spec.replace("-", "_") / "preset.toml"
    if not path.is_file():
        known = sorted(p.parent.name.replace("_", "-") for p in EXPERIMENTS.glob("*/preset.toml"))
        where = f"a study of {EXPERIMENTS} ({', '.join(known)})" if known else "a study name (source checkout only)"
        raise UsageError(f"--preset {spec}: not a table ({', '.join(PRESETS)}), a study file (FILE.toml) or {where}")
    study = load_study(path)
    if study.name.replace("-", "_") != path.parent.name:  # benchmark.json records the file's name, not the folder's
        raise ConfigError(f"{path}: name: {study.name!r}, but its folder names it {spec!r}")
    return study


def load_study(path: Path) -> StudyPreset:
    """A study from its TOML file: StudyPreset's fields at the top level, one [[methods]] table per StudyMethod.
    Any problem is one ConfigError naming the file and the key."""
    try:
        table = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--preset {path}: no such study file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"--preset {path}: cannot read it ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not TOML ({err})") from None
    # what the file sets, not how it is written (comments, order) nor the defaults of keys it leaves out, so a
    # later ldt with more keys reads the same study as the same settings
    settings = hashlib.sha256(json.dumps({k: v for k, v in table.items() if k not in UNPINNED},
                                         sort_keys=True).encode()).hexdigest()
    methods = table.pop("methods", None)
    dreams = table.pop("imaginations", [])
    if not isinstance(dreams, list) or not all(isinstance(d, dict) for d in dreams):
        raise ConfigError(f"{path}: imaginations: expected [[imaginations]] tables")
    if not isinstance(methods, list) or not methods or not all(isinstance(m, dict) for m in methods):
        raise ConfigError(f"{path}: methods: expected one or more [[methods]] tables")
    rows = []
    for i, m in enumerate(methods):
        where = f"{path}: methods[{i}]" + (f" ({m['name']})" if isinstance(m.get("name"), str) else "") + "."
        rows.append(StudyMethod(**_fields(StudyMethod, m, where)))
    imaginations = [StudyImagination(**_fields(StudyImagination, d, f"{path}: imaginations[{i}].", skip=()))
                    for i, d in enumerate(dreams)]
    study = StudyPreset(**_fields(StudyPreset, table, f"{path}: "), methods=rows, imaginations=imaginations,
                        settings_sha256=settings)
    if study.preregistration:  # named beside the preset file; kept absolute so the study finds it from anywhere
        study.preregistration = str((Path(path).parent / study.preregistration).resolve())
    _check_study(study, path)
    return study


def _fields(cls, table: dict, where: str, skip=("methods", "imaginations", "settings_sha256")) -> dict:
    """`table`'s keys as `cls`'s fields (but `skip`'s tables), each checked against its annotation; `where`
    prefixes every error."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    for key in table:
        if key not in fields:
            raise ConfigError(f"{where}{key}: unknown key (known: {', '.join(fields)})")
    for name, f in fields.items():
        if name not in table and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}{name}: missing (a study's file gives every key without a default)")
    hints = typing.get_type_hints(cls)
    return {key: _typed(value, hints[key], f"{where}{key}", key) for key, value in table.items()}


def _typed(value, hint, where: str, key: str):
    """`value` as `hint` (str, int, float, bool, `X | None`, `tuple[X, ...]`), or a ConfigError at `where`."""
    if isinstance(hint, types.UnionType):  # `int | None`: TOML has no null, None is the key left out
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    if typing.get_origin(hint) is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        return tuple(_typed(v, item, f"{where}[{i}]", key) for i, v in enumerate(value))
    number = isinstance(value, int) and not isinstance(value, bool)  # TOML's true is a Python int too
    if hint is float and (number or isinstance(value, float)):
        return float(value)
    if not (number if hint is int else isinstance(value, hint)):
        raise ConfigError(f"{where}: expected {_KINDS[hint]}, got {value!r}")
    if hint is int and value < (0 if key in MAY_BE_ZERO else 1):
        raise ConfigError(f"{where}: {value} is below {0 if key in MAY_BE_ZERO else 1}")
    if key in CHOICES and value not in CHOICES[key]:
        raise ConfigError(f"{where}: {value!r} is not one of {', '.join(CHOICES[key])}")
    return value


def _check_study(study: StudyPreset, path: Path) -> None:
    """What no single key shows: rows named once, sizes within the data, `versus` naming rows of the study."""
    names = [m.name for m in study.methods]
    for i, m in enumerate(study.methods):
        if m.name in names[:i]:
            raise ConfigError(f"{path}: methods[{i}].name: {m.name!r} names two rows (their cells would collide)")
        if any(s > study.episodes for s in m.sizes):
            raise ConfigError(f"{path}: methods[{i}] ({m.name}).sizes: {list(m.sizes)} exceed episodes = "
                              f"{study.episodes}")
    for key in ("versus", "paper_table"):
        for name in getattr(study, key):
            if name not in names:
                raise ConfigError(f"{path}: {key}: {name!r} is not a row of the study ({', '.join(names)})")
    if len(study.paper_table) == 1:
        raise ConfigError(f"{path}: paper_table: {list(study.paper_table)} names a DT row but no BC row")
    if study.curve_test_episodes > study.test_episodes:
        raise ConfigError(f"{path}: curve_test_episodes: {study.curve_test_episodes} exceeds test_episodes = "
                          f"{study.test_episodes} (a snapshot's tests are the first of the row's test seeds)")
    check_imaginations(study, path)
    if study.preregistration:
        from ldt.benchmark.preregistration import check_study, load_preregistration

        check_study(load_preregistration(Path(study.preregistration)), study)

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
    dream_flags, dream_deps = imagined_flags(out, study, m, seed)
    deps += dream_deps
    cut = ["--max-steps", str(study.max_steps)] if study.max_steps else []
    lerobot = m.trainer == "lerobot"
    if m.side and m.more_tests:  # the `more/` chunk runs before the side questions' chains
        raise ValueError(f"{m.name}: a side question gets no second draw of tests (more_tests)")
    if lerobot and size != study.episodes:  # the raw frames exist at the full size only (subsets are latent)
        raise ValueError(f"{m.name}: a LeRobot row runs at the study's full size only, not {size} episodes")
    verb, data = (["train-lerobot", m.model], Path(facts["raw"])) if lerobot else (["train", m.model], data)
    train = Cell(f"train/{tag}", [*verb, "--dataset", str(data), "--out", str(run), "--preset", study.train_preset,
                                  "--steps", str(m.steps), "--batch-size", str(m.batch_size), "--seed", str(seed),
                                  "--snapshots", str(study.snapshots), "--threads", "1", *flags, *m.flags, *dream_flags],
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
    return cells + _curve_cells(out, study, m, size, seed, test_seed, train.id)


def curve_path(out: Path, m: StudyMethod, size: int, seed: int, step: int) -> Path:
    return out / "eval-curve" / f"e{size}" / m.name / f"seed{seed}" / f"step{step}.json"


def _curve_cells(out: Path, study: StudyPreset, m: StudyMethod, size: int, seed: int, test_seed: int,
                 train_id: str) -> list:
    """A `curve_tests` row's every snapshot on the first `curve_test_episodes` test seeds: a learning curve in
    updates read on the test draw (reported beside the validation one, never used to choose)."""
    if not (m.curve_tests and study.curve_test_episodes and size == study.episodes):
        return []
    from ldt.training.snapshots import snapshot_path, snapshot_steps

    run, tag = run_dir(out, m, size, seed), f"{m.name}/e{size}/seed{seed}"
    return [_eval_cell(f"curve/{tag}/step{step}", str(snapshot_path(run, step)), study.curve_test_episodes,
                       test_seed, curve_path(out, m, size, seed, step), study, deps=(train_id,), weight=0.3)
            for step in snapshot_steps(m.steps, study.snapshots)]


def plan_study(out: Path, study: StudyPreset, facts: dict, latent: Path, test_seed: int) -> list:
    """Every cell after the data: subsets, relabellings, behaviour evals, and each method's chain."""
    cells = _data_prep_cells(out, study, latent)
    cells += imagination_cells(out, study, latent, lambda m, seed: (
        run_dir(out, m, study.episodes, seed) / "selected",
        f"{'target' if m.conditioned else 'select'}/{m.name}/e{study.episodes}/seed{seed}"))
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


def cost_key(m: StudyMethod, train_flags: tuple[str, ...] = ("--precision", "bf16")) -> str:
    """The row of scripts/study_costs.py's measurements a method's updates cost like (the DT family's at the
    study's precision: its `train_flags`)."""
    if m.model in ("dt", "bc"):
        bf16 = "bf16" in train_flags or "bf16" in m.flags
        return f"{m.model}-bf16" if bf16 else m.model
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
        key = cost_key(m, study.train_flags)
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
                if m.curve_tests and size == study.episodes and study.curve_test_episodes:
                    from ldt.training.snapshots import snapshot_steps

                    for step in snapshot_steps(m.steps, study.snapshots):  # the ids the curve cells have
                        out[f"curve/{tag}/step{step}"] = (study.curve_test_episodes * _length(study)
                                                          * per_step["dt-exact"])
    out.update(imagination_estimates(study, costs))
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
                          ("more tests", "more"), ("snapshot tests", "curve"))}
    if uses_world(study):
        parts["world model"] = cells["world"]
        parts["dreams"] = sum(v for c, v in cells.items() if c.startswith("imagine/"))
    parts["behaviour"] = sum(v for c, v in cells.items() if "/behaviour/" in c)
    parts["data"] = float(costs.get("data_cpu_s", 0.0))
    runs = sum(1 for c in cells if c.startswith("train/"))
    return {"runs": runs, "cpu_s": {k: round(v) for k, v in parts.items()}, "total_cpu_h": sum(parts.values()) / 3600}


__all__ = ["StudyMethod", "StudyPreset", "EXPERIMENTS", "find_study", "load_study", "plan_study", "data_cells",
           "run_dir", "estimate", "eval_path", "behaviour_path", "dataset_of", "cell_estimates", "more_path",
           "more_test_seed", "curve_path"]
