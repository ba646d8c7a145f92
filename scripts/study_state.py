"""Carries a paper-scale study's finished results from one machine session to the next.

    .venv/bin/python scripts/study_state.py save runs/paper-data docs/results/paper_data/state
    .venv/bin/python scripts/study_state.py restore docs/results/paper_data/state runs/paper-data

The study (`ldt benchmark --preset paper-data`) takes more CPU-hours than one session of a small machine has, and a
session keeps no files but the repository's. `save` copies what a finished chain (train -> select [-> target] ->
eval of one method, size and training seed) leaves that the report reads — its cell records with their CPU-seconds,
eval.json (and its second draw, eval-more/), validation.json, the selected checkpoint's config.json (a LeRobot
row's ldt_selection.json) — the CPU-seconds of attempts killed at the session's end (engine/attempts/: they
still count when the cell finishes), the data's content hash, the preregistration's pin, and an imagined
dataset's meta/ldt.json (its world model and dreams rerun only for rows still to finish); no dataset or
checkpoint (they are regenerated: the benchmark's data cell repeats itself bit for bit on one machine). `restore`
puts them back into an empty --out, so the same `ldt benchmark` command skips those chains, remakes the data
(refused if its hash differs: OUT/data_hash.json, which also names the stage that differs) and runs the rest. A
chain that was not finished is not saved: it reruns whole. paper-data's first data was made by hand, outside the
data cell, and its remake differs (docs/results/paper_data.md, "Status"): that state is results only.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

CHAIN_KINDS = ("train", "select", "target", "eval", "more")  # more: a finished row's second draw of tests
# preregistration.json: the registration's pin, written before the first cell ran (without it a restored study's
# contrasts would read as registered after its cells); world_hash.json: the imaginations' world model's pin
KEPT = (".ldt_run.json", "data_hash.json", "benchmark.json", "results.md", "figures/data_scaling.png", "figures/learning_curves.png",
        "figures/returns.png", "preregistration.json", "world_hash.json")


def _records(out: Path) -> dict[str, Path]:
    return {json.loads(p.read_text())["cell"]: p for p in sorted((out / "cells").glob("*.json"))}


def finished_chains(records: dict[str, Path]) -> set[str]:
    """Tags (METHOD/eSIZE/seedS) whose eval cell is recorded; and the behaviour rows (eval/behaviour/...)."""
    return {cid.split("/", 1)[1] for cid in records if cid.startswith("eval/")}


def _chain_tag(run_tag: str) -> str:
    """eSIZE/METHOD/seedS (a run folder) -> METHOD/eSIZE/seedS (its cells' tag)."""
    size, method, seed = run_tag.split("/")
    return f"{method}/{size}/{seed}"


def save(out: Path, dest: Path) -> int:
    records = _records(out)
    done = finished_chains(records)
    dest.mkdir(parents=True, exist_ok=True)
    kept: set[str] = set()
    for cid, path in records.items():
        kind, _, tag = cid.partition("/")
        # a snapshot's test (curve/METHOD/eSIZE/seedS/stepN) is a result of its own, kept once it ran
        if (kind in CHAIN_KINDS and tag in done) or kind == "curve":
            (dest / "cells").mkdir(exist_ok=True)
            shutil.copy2(path, dest / "cells" / path.name)
            kept.add(cid)
    # a run folder's files only for a finished chain: an unfinished one reruns whole, in a folder of its own
    runs = [p for p in out.glob("runs/*/*/*/validation.json")] + [p for p in out.glob("runs/*/*/*/selected/config.json")]
    runs += list(out.glob("runs/*/*/*/selected/ldt_selection.json"))  # a LeRobot row's choice (ldt select-checkpoint)
    tag_of = lambda p: "/".join(p.relative_to(out / "runs").parts[:3])  # noqa: E731  eSIZE/METHOD/seedS
    files = [p for p in out.glob("eval/**/*.json")] + [p for p in out.glob("eval-more/**/*.json")]
    files += list(out.glob("eval-curve/**/*.json"))
    files += list(out.glob("engine/attempts/*.json"))  # CPU of attempts killed at a session's end: still counted
    files += list(out.glob("imagined/**/meta/ldt.json"))  # what results.md says of each imagined dataset (kept / tried)
    files += [out / k for k in KEPT if (out / k).is_file()]
    files += [p for p in runs if _chain_tag(tag_of(p)) in done]
    for p in files:
        target = dest / p.relative_to(out)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, target)
    lost = _carry_unsaved_cpu(records, kept, dest)
    print(f"saved {len(kept)} cell records of {len(done)} finished rows and {len(files)} result files into {dest}"
          + (f"; the CPU of {lost} finished cells whose records stay behind, as earlier attempts" if lost else ""))
    return 0


def _carry_unsaved_cpu(records: dict[str, Path], kept: set[str], dest: Path) -> int:
    """A finished cell whose record is not saved (the data cell, a train cell of a chain still to finish) runs again
    on the next machine; its CPU so far goes with the state as an earlier attempt of that cell, so the rerun's
    record counts every attempt since the first start (engine/attempts/CELL.json, read by ldt.benchmark.cells)."""
    n = 0
    for cid, path in records.items():
        if cid in kept:
            continue
        cpu = json.loads(path.read_text()).get("cpu_seconds")
        if cpu:
            target = dest / "engine" / "attempts" / path.name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(json.dumps({"earlier": [round(float(cpu), 2)]}) + "\n")
            n += 1
    return n


def _refuse(message: str) -> None:
    """One line on stderr and exit 2, as ldt's verbs refuse."""
    print(f"study_state: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _check_saved_state(src: Path) -> None:
    """A saved state is a folder holding benchmark.json and cells/*.json, each a whole JSON object: anything else
    (a missing folder, a file, a truncated record) is refused before one file is copied."""
    if not src.is_dir():
        _refuse(f"{src}: {'is a file, not a' if src.exists() else 'no such'} saved study state folder "
                         "(what `study_state.py save` wrote)")
    records = sorted((src / "cells").glob("*.json")) if (src / "cells").is_dir() else []
    if not (src / "benchmark.json").is_file() or not records:
        _refuse(f"{src}: not a saved study state (needs benchmark.json and cells/*.json)")
    for path in [src / "benchmark.json", *records, *([src / "data_hash.json"] if (src / "data_hash.json").exists()
                                                     else [])]:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            _refuse(f"{path}: not valid JSON ({str(err).splitlines()[0]}); the saved state is damaged")
        if not isinstance(data, dict) or (path.parent.name == "cells" and "cell" not in data):
            _refuse(f"{path}: not a {'cell record' if path.parent.name == 'cells' else 'JSON object'}")


def restore(src: Path, out: Path) -> int:
    if (out / "cells").is_dir() and any((out / "cells").iterdir()):
        _refuse(f"{out}: already holds cell records; restore into an empty --out")
    _check_saved_state(src)
    n = 0
    for p in src.rglob("*"):
        if p.is_file():
            target = out / p.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, target)
            n += 1
    kept = src / "benchmark.json"  # the study's name as its first command recorded it
    name = json.loads(kept.read_text())["settings"]["preset"] if kept.is_file() else "STUDY"
    print(f"restored {n} files into {out}; run the same `ldt benchmark --preset {name} --out {out}` (or its file)")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save")
    s.add_argument("out", type=Path)
    s.add_argument("dest", type=Path)
    r = sub.add_parser("restore")
    r.add_argument("src", type=Path)
    r.add_argument("out", type=Path)
    args = parser.parse_args()
    return save(args.out, args.dest) if args.cmd == "save" else restore(args.src, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
