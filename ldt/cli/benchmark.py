"""`ldt benchmark`: every offline method x training seeds on one latent dataset, evaluated alike, into results.md.

    ldt benchmark --preset cpu --out runs/bench          # data (ldt reproduce's stages) + the whole table
    ldt benchmark --preset tiny --dataset LATENT --out D # on an existing latent dataset
    ldt benchmark --preset experiments/paper_claim/preset.toml --out runs/paper-claim   # a study

Each cell is one `ldt` command run as its own process (its log in `OUT/logs/`), done once `OUT/cells/CELL.json`
is written, so the same command after an interruption skips finished cells and resumes a half-trained one. A table
preset runs in ldt.benchmark.table_run, a study (a preset file) in ldt.benchmark.study_run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ldt.benchmark.cells import add_arguments as add_engine_arguments
from ldt.benchmark.plan import TEST_SEED
from ldt.benchmark.presets import METHODS, PRESETS
from ldt.core.argtypes import positive_float, positive_int


# ---- the command -----------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="tiny", metavar="TABLE|FILE.toml|STUDY",
                        help="a table (tiny, cpu, cpu-best), a study's preset file (experiments/*/preset.toml), or, "
                             "in a source checkout, a study's name (paper-data, paper-history; experiments/README.md)")
    parser.add_argument("--estimate", action="store_true",
                        help="a study: print its CPU-hours from measured costs (--costs) and stop")
    parser.add_argument("--costs", type=Path, default=Path("docs/results/paper_data/costs.json"),
                        help="per-update and per-env-step CPU costs (scripts/study_costs.py) for --estimate")
    parser.add_argument("--out", type=Path, required=True, help="folder for the data, every run and results.md")
    parser.add_argument("--dataset", "--data", dest="dataset", default=None, metavar="LATENT_DIR|ID[@REV]",
                        help="run on this latent dataset, a folder or a Hub id (as `ldt push --with-inputs` left it), "
                             "instead of making the preset's data (no `data` cell)")
    parser.add_argument("--methods", default=None, metavar="M1,M2,...",
                        help=f"rows to run (default: the preset's): {', '.join(METHODS).replace('%', '%%')}")
    parser.add_argument("--seeds", type=positive_int, default=None, help="training seeds per method (default 3)")
    parser.add_argument("--epochs", type=positive_float, default=None,
                        help="passes over the data's frames for every method (the preset's sample budget)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="cells in parallel (default: every core, os.cpu_count())")
    parser.add_argument("--test-seed", type=positive_int, default=TEST_SEED, help="draws the test seeds")
    parser.add_argument("--validation-renderer", choices=["exact", "fast"], default="exact",
                        help="draws the validation episodes of the DT's target search (fast: ~2x cheaper episodes, "
                             "other pixels; see the README's Renderers); test episodes always use exact")
    add_engine_arguments(parser)  # --executor local|ray|slurm: the cells as datatrove tasks (ldt.benchmark.cells)


def run(args) -> int:
    if args.preset not in PRESETS:  # a study (a file or its name): its own plan, chunks and report
        from ldt.benchmark.study_run import run_study

        return run_study(args)
    from ldt.benchmark.table_run import run_table

    return run_table(args)
