"""Provenance by Hub id: the inputs a dataset or checkpoint records, and what `ldt push` does with local ones.

Every artefact records its inputs as `{repo_id, revision, hash}` (a dataset's source and encoder in
`meta/ldt.json`, its behaviour policies' checkpoints; a checkpoint's training dataset and encoder in
`config.json`). An input is *local* when it came from a folder (`local: true`, or no revision: the Hub always
gives a commit). A pushed artefact must work from its id alone, so `ldt push` re-points each local input at
the Hub copy of that folder, found through the `.ldt_push.json` marker its own `ldt push` left in it, and
refuses (naming the push to run first) when there is none. The marker records the pushed id, commit and
content hash; the local folder's hash at push time guards against a folder changed since.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ldt.core.errors import ContractError, HubError
from ldt.hub.ids import is_repo_id
from ldt.core.atomic import atomic_write_text
from ldt.data.contracts import dataset_hash, folder_hash

MARKER = ".ldt_push.json"  # written into a folder by its successful `ldt push`; never uploaded
HASH_KEYS = ("hash", "content_hash")


@dataclass
class Input:
    """One recorded input of an artefact: where it sits in the metadata, and the record itself (mutable)."""

    label: str  # e.g. "encoder", "source dataset", "behaviour policy 1"
    kind: str  # "model" | "dataset": what kind of folder the input is
    record: dict

    @property
    def repo_id(self) -> str:
        return str(self.record.get("repo_id") or "")

    @property
    def hash(self) -> str | None:
        return next((self.record[k] for k in HASH_KEYS if self.record.get(k)), None)

    def is_local(self) -> bool:
        rec, rid = self.record, self.repo_id
        if rec.get("local") is True or not is_repo_id(rid) or Path(rid).exists():
            return True
        return "revision" in rec and not rec["revision"]  # a Hub input always has its commit


def metadata_file(root: Path, kind: str) -> Path:
    """Where an artefact keeps its input records: meta/ldt.json for a dataset, config.json for a checkpoint."""
    return root / "meta" / "ldt.json" if kind == "dataset" else root / "config.json"


def read_metadata(root: Path, kind: str) -> dict:
    path = metadata_file(root, kind)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ContractError(f"{path}: not valid JSON ({err})") from None
    return data if isinstance(data, dict) else {}


def inputs_of(meta: dict, kind: str) -> Iterator[Input]:
    """The input records inside an artefact's metadata (the dicts themselves, so a rewrite lands in `meta`)."""
    def rec(value) -> dict | None:
        return value if isinstance(value, dict) and value.get("repo_id") else None

    if kind == "dataset":
        if rec(meta.get("source")):
            yield Input("source dataset", "dataset", meta["source"])
        if rec(meta.get("encoder")):
            yield Input("encoder", "model", meta["encoder"])
        for i, pol in enumerate(meta.get("policies") or []):
            if isinstance(pol, dict) and rec(pol.get("checkpoint")):
                yield Input(f"behaviour policy {pol.get('index', i)} ({pol.get('spec', '?')})", "model",
                            pol["checkpoint"])
    else:
        if rec(meta.get("dataset")):
            yield Input("training dataset", "dataset", meta["dataset"])
        if rec(meta.get("encoder")):
            yield Input("encoder", "model", meta["encoder"])
        if rec(meta.get("world_model")):  # mopo's: its rollouts were dreamt in it
            yield Input("world model", "model", meta["world_model"])


def content_hash(root: Path, kind: str) -> str:
    """The hash consumers pin an input by: ldt.data.contracts.dataset_hash for a dataset, folder_hash for a checkpoint."""

    return dataset_hash(root) if kind == "dataset" else folder_hash(root)


def read_push_marker(folder: Path) -> dict | None:
    """The `.ldt_push.json` of a folder's last push (its Hub id, commit and hashes), or None.
    Not the run marker of ldt.core.runs, which says which verb made a folder."""
    path = folder / MARKER
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None  # a damaged marker is as good as none: the folder is pushed again


def write_push_marker(folder: Path, repo_id: str, revision: str, pushed_hash: str, local_hash: str,
                      source: dict | None = None) -> None:
    """`source`: a pushed derived dataset's own source record, so a checkpoint trained on it can name both."""

    data = {"repo_id": repo_id, "revision": revision, "hash": pushed_hash, "local_hash": local_hash}
    if source:
        data["source"] = {"repo_id": source.get("repo_id"), "revision": source.get("revision")}
    atomic_write_text(folder / MARKER, json.dumps(data, indent=2) + "\n")


def push_command(folder: Path, repo_id: str) -> str:
    return f"ldt push {folder} --repo-id {repo_id}"


def repoint(artefact: Path, inp: Input, push_input=None, free_id=None) -> None:
    """Rewrite a local input's record to name its Hub copy by id, revision and hash; refuse if there is none.

    `push_input(folder, inp)` (for `--with-inputs`) pushes a never-pushed input first, or names the repo that
    already holds it; `free_id(folder, inp)` is the repo id the refusal suggests (one that clobbers nothing).
    """
    folder = Path(inp.repo_id)
    if not folder.is_dir():
        raise HubError(f"{artefact}: its {inp.label} is the local folder {inp.repo_id!r}, which is not here and "
                       f"was never pushed; push it from the machine that has it, then retrain or re-encode")
    current = content_hash(folder, inp.kind)
    if inp.hash is not None and inp.hash != current:
        raise HubError(f"{artefact}: its {inp.label} {folder} has changed since it was used (hash "
                       f"{current[:12]}… != recorded {inp.hash[:12]}…); cannot publish a record of it")
    marker = read_push_marker(folder)
    if marker is not None and marker.get("local_hash") != current:
        marker = None  # changed since its push: that Hub copy is not this folder
    if marker is None:
        if push_input is None:
            where = free_id(folder, inp) if free_id is not None else f"NAMESPACE/{folder.name}"
            raise HubError(f"{artefact}: its {inp.label} is the local folder {folder}, not on the Hub; "
                           f"push it first: {push_command(folder, where)} (or pass --with-inputs)")
        push_input(folder, inp)
        marker = read_push_marker(folder)
    hash_key = next((k for k in HASH_KEYS if k in inp.record), "hash")
    for key in ("local", *HASH_KEYS):
        inp.record.pop(key, None)
    inp.record.update(repo_id=marker["repo_id"], revision=marker["revision"])
    inp.record[hash_key] = marker["hash"]
    if inp.kind == "dataset" and marker.get("source"):
        inp.record["source"] = dict(marker["source"])  # e.g. the raw dataset behind a latent one


__all__ = ["Input", "MARKER", "inputs_of", "read_metadata", "metadata_file", "content_hash", "read_push_marker",
           "write_push_marker", "repoint", "push_command"]
