"""What `ldt benchmark` and its studies read of their latent dataset, and the test-seed checks they share."""

from __future__ import annotations

from pathlib import Path

from ldt.core.errors import DataError, UsageError


def dataset_facts(latent: Path) -> dict:
    """Frames, seeds, the best return and the behaviour policy specs of a latent dataset."""
    import numpy as np

    from ldt.data.contracts import read_columns, read_ldt_meta

    cols = read_columns(latent, ["seed", "return_to_go", "frame_index"])
    starts = cols["frame_index"] == 0
    meta = read_ldt_meta(latent)
    specs = [p["spec"] for p in meta.get("policies", [])]
    return {"frames": int(len(cols["seed"])), "seeds": sorted({int(s) for s in np.unique(cols["seed"])}),
            "best_return": float(cols["return_to_go"][starts].max()), "behaviour": list(dict.fromkeys(specs))}


def check_test_seeds(test: list[int], data_seeds: list[int], val: list[int], first: list[int] = (),
                     name: str = "test") -> None:
    """Refuse `name` seeds that are also training, validation or (for a second draw) `first` test seeds."""
    for what, other in (("the dataset's episodes", data_seeds), ("the validation seeds", val),
                        ("the first draw of test seeds", first)):
        overlap = sorted(set(test) & set(other))
        if overlap:
            raise UsageError(f"{len(overlap)} {name} seed(s) are also {what} (e.g. {overlap[:3]}); "
                             "choose another --test-seed")


def study_data(spec: str) -> tuple[Path, str]:
    """The latent dataset a benchmark runs on, `--dataset DIR` or `--dataset ID[@REV]` (pulled into the Hub cache,
    as `ldt push --with-inputs` left it: its raw dataset and VAE-GAN are fetched from their records when a cell
    needs them), and what a resume must repeat: the folder's absolute path, or the id at the commit it resolved to.
    A study on pulled data makes no data of its own, so it resumes on any CPU; OUT/data_hash.json still pins the
    content."""
    from ldt.hub import resolve_dataset

    resolved = resolve_dataset(spec)
    root = Path(resolved.root)
    return root, (str(root.resolve()) if resolved.local else f"{resolved.repo_id}@{resolved.revision}")


def raw_source(latent: Path) -> Path:
    """The raw dataset a latent one was encoded from (its meta/ldt.json `source`): LeRobot's rows train on it."""
    from ldt.data.contracts import read_ldt_meta
    from ldt.hub import resolve_dataset

    src = read_ldt_meta(latent).get("source") or {}
    if not src.get("repo_id"):
        raise DataError(f"{latent}: meta/ldt.json names no source dataset; LeRobot rows need the raw frames")
    rev = src.get("revision")
    return Path(resolve_dataset(src["repo_id"] if not rev or Path(src["repo_id"]).is_dir()
                                else f"{src['repo_id']}@{rev}").root)


__all__ = ["dataset_facts", "check_test_seeds", "raw_source", "study_data"]
