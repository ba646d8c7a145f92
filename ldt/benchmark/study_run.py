"""Runs a study (`ldt benchmark --preset FILE.toml`, ldt.benchmark.study): the data, then its cells chunk by chunk
on the engine (ldt.benchmark.cells), a results.md after each chunk (ldt.benchmark.study_report)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ldt.benchmark.data import study_data
from ldt.benchmark.imagination import WORLD, check_same_world, needed
from ldt.benchmark.state import open_benchmark
from ldt.benchmark.study import StudyPreset, data_cells, estimate, find_study, more_test_seed, plan_study
from ldt.benchmark.study_report import write_study_results
from ldt.core.errors import UsageError


def run_study(args) -> int:
    """`ldt benchmark --preset FILE.toml`: data, then the cells chunk by chunk on the engine, then results.md."""
    from dataclasses import replace

    from ldt.benchmark.cells import Ledger, check_failed, engine_options, execute

    study = find_study(args.preset)  # a bad file or name: one line, before --out is touched
    if getattr(args, "estimate", False):
        return print_estimate(study, args.costs)
    engine = engine_options(args, args.workers or os.cpu_count() or 1)
    out = args.out.resolve()
    given, data = study_data(args.dataset) if args.dataset else (None, None)
    test_seed = study_test_seed(study, args.test_seed)
    # the study's name, not the --preset text: its file and its name resume the same folder
    save_wall = open_benchmark(out, {"preset": study.name, "test_seed": test_seed, "dataset": data})
    ledger = Ledger(out)
    registered = _registered(out, study, ledger)
    if args.dataset is None:
        match_pinned_kernels(out, refuse=not ledger.done("data"))  # before an hour of data stage, not after it
        if (failed := execute(data_cells(out, study, engine.workers), out, ledger, replace(engine, workers=1),
                              save_wall)) is None:
            return 0  # submitted to Slurm: rerun the same command once the data is made
        check_failed(out, failed)
    else:  # no data to remake: a resume on another CPU caps its kernels at the first run's where it can
        match_pinned_kernels(out, refuse=False)
    latent = out / "data" / "latent" if given is None else given
    check_same_data(out, latent)
    if registered is not None:
        from ldt.benchmark.preregistration import check_registered_data

        check_registered_data(registered[0], json.loads((out / "data_hash.json").read_text())["latent"])
    # the cells train from the id at its commit, so their checkpoints record where the data lives on the Hub
    facts, cells = _planned(out, study, latent, test_seed, Path(data) if data else latent)
    cells = needed(cells, ledger)  # no world model or dreams for rows already finished (a restored study)
    for tag in reopen_unweighted(out, cells, ledger):
        print(f"[benchmark] {tag}: its checkpoint is not here (a restored row: results only); its chain retrains "
              "for the cells still to test it", flush=True)
    failed, estimates = [], _estimates(study, args, facts["behaviour"])
    for group in _chunks(study, cells, workers=engine.workers):
        failed += list(execute(group, out, ledger, engine, save_wall, costs=estimates) or [])
        check_same_world(out)  # (once the world model is made: before a dream reads it)
        write_study_results(out, study, facts, cpu_seconds(ledger), name=study.name, estimates=estimates,
                            registered=registered)
    print(f"[benchmark] results: {out / 'results.md'}")
    check_failed(out, failed)
    return 0


def study_test_seed(study: StudyPreset, flag: int) -> int:
    """The test draw: the study's own `test_seed` where its file names one (a registered draw), else --test-seed."""
    from ldt.benchmark.plan import TEST_SEED

    if study.test_seed is None:
        return flag
    if flag not in (TEST_SEED, study.test_seed):
        raise UsageError(f"--test-seed {flag}: the study {study.name} names its own test draw (test_seed = "
                         f"{study.test_seed}); leave the flag out")
    return study.test_seed


def _registered(out: Path, study: StudyPreset, ledger):
    """(the preregistration, its standing) for a study that names one, else None; pinned on the first run."""
    if not study.preregistration:
        return None
    from ldt.benchmark.preregistration import load_preregistration, pin

    reg = load_preregistration(Path(study.preregistration))
    ran = [c for c in ledger.records() if c.split("/")[0] not in ("data", "subset", "relabel")]
    return reg, pin(out, reg, len(ran), study.settings_sha256)


def check_same_data(out: Path, latent: Path) -> None:
    """OUT/data_hash.json pins the latent dataset every recorded cell used; other data is refused before any cell
    reads it. The data stage repeats itself for the same command on the same machine (its torch stages at the
    data cell's --threads 1: a thread count changes the floating-point sums), so a remade dataset normally passes.
    Beside the latent's hash the file keeps the raw dataset's and the VAE-GAN's (meta/ldt.json records both), so a
    refusal says which stage made different data, and the raw dataset's parts' (its rows, episode index, info,
    videos), so that it says which files."""
    from ldt.data.contracts import dataset_hash, read_ldt_meta
    from ldt.core.precision import kernels_in_use

    path, current = out / "data_hash.json", dataset_hash(latent)
    meta = read_ldt_meta(latent)
    inputs = {"raw": (meta.get("source") or {}).get("content_hash"), "encoder": (meta.get("encoder") or {}).get("hash")}
    parts = _raw_parts(meta)
    if path.is_file():
        pinned = json.loads(path.read_text())
        if pinned["latent"] != current:
            if pinned.get("raw") and pinned["raw"] != inputs["raw"]:
                differ = [k for k, v in parts.items() if (pinned.get("raw_parts") or {}).get(k, v) != v]
                where = (f"; the raw dataset already differs ({', '.join(differ) or 'collect'}, or the PPO behaviour "
                         "policy it drove)")
            elif pinned.get("encoder") and pinned["encoder"] != inputs["encoder"]:
                where = "; the raw dataset is the same, the VAE-GAN trained on it differs"
            else:
                where = ""
            raise UsageError(f"{latent}: its content hash {current[:12]}… differs from the {pinned['latent'][:12]}… "
                             f"the recorded cells of {out} were trained and tested on{where}; use another --out")
    else:
        path.write_text(json.dumps({"latent": current, **inputs, "raw_parts": parts, "path": str(latent),
                                    "cpu": kernels_in_use()}, indent=2) + "\n")


def _raw_parts(meta: dict) -> dict[str, str]:
    """The raw dataset's part hashes, where it is a folder at hand (a pulled one is pinned by its revision)."""
    from ldt.data.contracts import dataset_part_hashes

    root = Path((meta.get("source") or {}).get("repo_id") or "")
    return dataset_part_hashes(root) if (root / "meta" / "info.json").is_file() else {}


def match_pinned_kernels(out: Path, refuse: bool = True) -> None:
    """Runs this study's cells with the kernels of the CPU that made its data, or refuses to remake that data.

    torch's fp32 kernels round differently on CPUs with other instruction sets, so the PPO, the VAE-GAN and every
    latent would differ (seen: paper-data's 303 episodes, made on an AMX CPU, came out different remade on an
    AVX2-only one, after 68 minutes of data stage). A CPU with more sets caps its kernels at the pinned ones
    (ldt.core.precision.KERNEL_CAPS, in this process's environment, which every cell inherits); the data's
    content hash is checked after its stage all the same. With fewer sets there is no cap: refused.
    """
    from ldt.core.precision import cpu_kernels, describe_cpu, kernel_caps

    path = out / "data_hash.json"
    pinned = json.loads(path.read_text()).get("cpu") if path.is_file() else None
    here = cpu_kernels()
    caps = kernel_caps(pinned, here) if pinned else {}
    if caps:
        os.environ.update(caps)
        print(f"[benchmark] {out}: its data was made on a CPU with {describe_cpu(pinned)}; this one has "
              f"{describe_cpu(here)}: its cells run capped at the first one's kernels "
              f"({' '.join(f'{k}={v}' for k, v in caps.items())})")
    elif caps is None and not refuse:
        print(f"[benchmark] {out}: its cells so far ran on a CPU with {describe_cpu(pinned)}; this one has "
              f"{describe_cpu(here)} and no cap gives it those kernels: the cells still to run compute with this "
              "CPU's (the same commands, not the same floating-point sums)", flush=True)
    elif caps is None:
        raise UsageError(f"{out}: its data was made on a CPU with {describe_cpu(pinned)}; this one has "
                         f"{describe_cpu(here)}. "
                         "Remade here, the data would differ from the one its recorded cells used (torch's kernels "
                         "round differently, and no cap gives this CPU the first one's): run it on a CPU like the "
                         "first, or use another --out")


def reopen_unweighted(out: Path, cells: list, ledger) -> list[str]:
    """Chains whose cells still to run test a checkpoint that is not here, reopened; their tags.

    scripts/study_state.py carries finished rows to the next machine as results only (no weights), so a cell
    added to a finished row later (its `more/` tests) would find RUN/selected without a model. The chain's
    train/select/target records and its run folder are set aside under OUT/engine/reopened/, and the chain
    retrains (deterministic on one machine: the same checkpoint) before that cell runs; its eval record stays.
    """
    import shutil

    reopened = []
    for c in cells:
        # only a cell whose dependencies are all recorded (but the world model, which a restore remakes): one still
        # waiting on its chain's select is not stuck
        if ledger.done(c.id) or "--policy" not in c.argv or not all(ledger.done(d) for d in c.deps if d != WORLD):
            continue
        policy = Path(c.argv[c.argv.index("--policy") + 1].removeprefix("lerobot:"))
        # the chain whose checkpoint it reads: its own, or (a dream) the dreaming row's
        snapshot = policy.parent.name == "snapshots"  # a `curve/` cell tests RUN/snapshots/step-N
        run = policy.parent.parent if snapshot else policy.parent
        train = next((t for t in cells if t.id.startswith("train/") and t.output == run), None)
        tag = train.id.split("/", 1)[1] if train is not None else ""
        if tag in reopened:
            continue
        if (train is None or not ledger.done(train.id) or not (policy.name == "selected" or snapshot)
                or (policy / "model.safetensors").is_file()
                or (train.output is not None and (train.output / "snapshots").is_dir())):  # weights are here
            continue
        aside = out / "engine" / "reopened" / tag
        aside.mkdir(parents=True, exist_ok=True)
        for kind in ("train", "select", "target"):
            if ledger.done(f"{kind}/{tag}"):
                shutil.move(ledger.path(f"{kind}/{tag}"), aside / f"{kind}.json")
        if train.output is not None and train.output.exists():
            shutil.rmtree(aside / "run", ignore_errors=True)
            shutil.move(train.output, aside / "run")
        reopened.append(tag)
    return reopened


def _planned(out: Path, study: StudyPreset, latent: Path, test_seed: int, cell_data: Path | None = None):
    from ldt.benchmark.data import check_test_seeds, dataset_facts, raw_source
    from ldt.env.factory import DEFAULT_VAL_SEED, draw_seeds

    facts = dataset_facts(latent)
    if any(m.trainer == "lerobot" for m in study.methods):  # LeRobot rows train on the frames the latents encode
        facts["raw"] = str(raw_source(latent))
    test, val = draw_seeds(test_seed, study.test_episodes), draw_seeds(DEFAULT_VAL_SEED, max(50, study.val_episodes))
    check_test_seeds(test, facts["seeds"], val)
    if study.more_test_episodes:  # the second draw: new tracks, none a first test, training or validation one
        check_test_seeds(draw_seeds(more_test_seed(test_seed), study.more_test_episodes), facts["seeds"], val,
                         first=test, name="second-draw test")
    return facts, plan_study(out, study, facts, cell_data or latent, test_seed)


def _chunks(study: StudyPreset, cells: list, workers: int = 2) -> list[list]:
    """The cells in the order they run: the data preparation and behaviour rows, then the full-size table a training
    seed at a time (2 × `workers` methods' chains of a seed a chunk, each with its snapshots' tests, and as many
    seeds as give `workers` chains that wait on none of the others: a session that stops keeps every finished chain,
    and scripts/study_state.py carries finished chains, not finished cells), then the
    headline rows' more test episodes (`more/`: while their checkpoints are on this machine), then the smaller sizes
    of the data-scaling curve (a method's sizes together), then the one-seed side questions (`side`)."""
    prep = [c for c in cells if c.id.split("/")[0] in ("subset", "relabel", "world")
            or c.id.startswith("eval/behaviour/")]
    dreams = {c.id: c for c in cells if c.id.startswith("imagine/")}  # in the chunk of the first row they feed
    more = [c for c in cells if c.id.startswith("more/")]
    pairs = [(m, s) for s in sorted(study.sizes(), reverse=True) for m in study.methods if s in study.sizes_of(m)]

    skip = {c.id for c in (*prep, *more, *dreams.values())}

    def chunk(tags: list[str]) -> list:
        group = [c for c in cells if c.id not in skip and any(t in f"/{c.id}/" for t in tags)]
        skip.update(c.id for c in group)
        fed = [dreams.pop(d) for c in group for d in c.deps if d in dreams]
        return group + fed

    def seeds(m, size) -> list[str]:
        head = f"train/{m.name}/e{size}/"
        return sorted({c.id[len(head):] for c in cells if c.id.startswith(head)}, key=lambda s: int(s[4:]))

    def by_seed(some: list) -> list[list]:  # (method, size) chains a seed at a time
        rows = [[f"/{m.name}/e{size}/{seed}/" for seed in seeds(m, size)] for m, size in some]
        return [chunk([r[i] for r in rows if i < len(r)]) for i in range(max(map(len, rows)))]

    def by_two(chains: list) -> list[list]:
        return [chunk([f"/{m.name}/e{size}/" for m, size in chains[i:i + 2]]) for i in range(0, len(chains), 2)]

    full = [p for p in pairs if not p[0].side and p[1] == study.episodes]
    # a chunk's waves wait for its longest cell: with twice as many chains as cores, the heaviest-first pool fills
    # the cores the short chains free while the long one trains (dt's 24k updates beside bc's idled a core ~26 min)
    width = max(2, 2 * workers)
    table = [g for i in range(0, len(full), width) for g in _independent(by_seed(full[i:i + width]), workers)]
    # the smaller sizes a method at a time (its 150 and 60 in one chunk): a study stopped part-way has whole
    # curves for the rows listed first
    scaling = [[p for p in pairs if p[0] is m and p[1] != study.episodes] for m in study.methods if not m.side]
    later = [*([more] if more else []), *(chunk([f"/{m.name}/e{s}/" for m, s in ps]) for ps in scaling if ps),
             *by_two([p for p in pairs if p[0].side])]
    return [g for g in (prep, *table, *later) if g]


def _groups_apart(cells: list) -> int:
    """How many sets of `cells` wait on no cell of another (dependencies among them linking a set)."""
    root = {c.id: c.id for c in cells}

    def find(x: str) -> str:
        while root[x] != x:
            x = root[x] = root[root[x]]
        return x

    for c in cells:
        for d in c.deps:
            if d in root:
                root[find(c.id)] = find(d)
    return len({find(c.id) for c in cells})


def _independent(chunks: list[list], workers: int) -> list[list]:
    """Consecutive seeds' chunks merged until each holds `workers` sets of chains that wait on none of the others:
    a seed whose rows all learn from one dreamer's dreams is one such set, and alone it would leave cores idle
    while its dreamer trains, then while its dreams are made."""
    out: list[list] = []
    for group in chunks:
        if out and _groups_apart(out[-1]) < workers:
            out[-1] = out[-1] + group
        else:
            out.append(group)
    return out


def _estimates(study: StudyPreset, args, behaviour: list[str]) -> dict[str, float] | None:
    """Each cell's estimated CPU-seconds from --costs, shown beside its actual ones in results.md (none: no file)."""
    from ldt.benchmark.study import cell_estimates

    path = Path(getattr(args, "costs", "") or "")
    return cell_estimates(study, read_costs(path, study), behaviour) if path.is_file() else None


def read_costs(path: Path, study: StudyPreset) -> dict:
    """scripts/study_costs.py's JSON, checked field by field: one line naming the file and the field."""
    from ldt.core.checked_reads import read_json
    from ldt.core.errors import DataError

    costs = read_json(path, what="cost table JSON")
    need = {"train_cpu_s_per_update": (), "eval_cpu_s_per_step": ("dt-exact", f"dt-{study.val_renderer}")}
    for name, keys in need.items():
        table = costs.get(name)
        if not isinstance(table, dict):
            raise DataError(f"{path}: field {name!r} missing or not an object (CPU-seconds by row)")
        bad = [k for k, v in table.items() if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0]
        missing = [k for k in keys if k not in table]
        if bad or missing:
            raise DataError(f"{path}: field {name!r}: " + (f"{bad[0]!r} is not a CPU-seconds number"
                                                           if bad else f"no {missing[0]!r} entry"))
    for name in ("data_cpu_s", "world_cpu_s_per_step", "imagine_cpu_s_per_segment",
                 "imagine_keep_all_cpu_s_per_segment"):  # optional: 0 where not measured
        value = costs.get(name, 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise DataError(f"{path}: field {name!r} is not a CPU-seconds number")
    return costs


def print_estimate(study: StudyPreset, costs_path: Path, name: str | None = None) -> int:
    if not Path(costs_path).is_file():
        raise UsageError(f"--costs {costs_path}: no such file; measure it with scripts/study_costs.py")
    from ldt.core.precision import cpu_kernels, describe_cpu

    costs = read_costs(Path(costs_path), study)
    est = estimate(study, costs)
    print(f"{name or study.name}: {est['runs']} training runs; estimated CPU-hours by stage:")
    for k, v in est["cpu_s"].items():
        print(f"  {k:14s} {v / 3600:6.2f}")
    print(f"  {'total':14s} {est['total_cpu_h']:6.2f}")
    measured, here = costs.get("cpu"), cpu_kernels()
    if measured and measured.get("isa") != here["isa"]:
        print(f"note: {costs_path} was measured on a CPU with {describe_cpu(measured)}; this one has "
              f"{describe_cpu(here)}, so the estimate can be far off here (bf16 rows most): "
              "remeasure with scripts/study_costs.py")
    return 0


def cpu_seconds(ledger) -> dict[str, float]:
    """CPU-seconds of every recorded cell (wall seconds for records written before CPU time was kept)."""
    return {cell: float(rec.get("cpu_seconds", rec.get("seconds", 0.0))) for cell, rec in ledger.records().items()}


__all__ = ["run_study", "print_estimate", "cpu_seconds"]
