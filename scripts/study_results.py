"""Rewrite a paper-scale study's results.md and figures from its finished cells, with this checkout's report code.

    python scripts/study_results.py runs/paper-data [--preset experiments/paper_data/preset.toml] [--costs ...]

`ldt benchmark --preset FILE.toml` writes results.md after every chunk; this redoes it without running any cell
(after a change to the report, or to read a study that another machine is still running).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ldt.benchmark.cells import Ledger
from ldt.benchmark.data import dataset_facts
from ldt.benchmark.study import find_study
from ldt.benchmark.study_report import write_study_results
from ldt.benchmark.study_run import _estimates, _registered, cpu_seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="the study's --out folder")
    parser.add_argument("--preset", default="paper-data",
                        help="the study's preset.toml, or its name under experiments/ (as `ldt benchmark --preset`)")
    parser.add_argument("--costs", default=str(Path(__file__).resolve().parents[1] / "docs" / "results" /
                                               "paper_data" / "costs.json"),
                        help="measured costs (scripts/study_costs.py) for the estimate beside each actual")
    parser.add_argument("--dataset", type=Path, default=None, help="the latent dataset (default: OUT/data/latent)")
    args = parser.parse_args(argv)
    study, out = find_study(args.preset), args.out.resolve()
    facts = dataset_facts(args.dataset or out / "data" / "latent")
    ledger = Ledger(out)
    # a registered study's contrasts, standing as OUT/preregistration.json pinned them (the section it leads with)
    path = write_study_results(out, study, facts, cpu_seconds(ledger), name=study.name,
                               estimates=_estimates(study, args, facts["behaviour"]),
                               registered=_registered(out, study, ledger))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
