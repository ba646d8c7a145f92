"""Where `ldt push --with-inputs` puts each input, and what that repo already holds: an input never overwrites
another artefact's repo.

Every repo ldt pushes carries `ldt_content.json` (its content hashes; no hash of ldt covers the file itself), so
before an input is pushed to `NAMESPACE/<its folder name>` (or the repo `--input-repo` / `--inputs-prefix` names)
the push reads what is there: nothing (push it), the same content (reuse that revision, push nothing), or another
artefact (refuse in one line naming both, and a repo id that is free).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ldt.core.errors import HubError, UsageError

CONTENT_FILE = "ldt_content.json"


@dataclass
class InputRepos:
    """The repo each input goes to: named by `--input-repo NAME=ID` (NAME: the input's folder name or its label,
    e.g. `encoder`), else `NAMESPACE/<PREFIX><folder name>`."""

    namespace: str
    named: dict[str, str] = field(default_factory=dict)
    prefix: str = ""

    @classmethod
    def parse(cls, namespace: str, pairs: list[str] | None, prefix: str | None) -> "InputRepos":
        named = {}
        for pair in pairs or []:
            name, sep, repo_id = pair.partition("=")
            if not sep or not name or "/" not in repo_id:
                raise UsageError(f"--input-repo {pair!r}: expected NAME=NAMESPACE/REPO (NAME: the input's folder "
                                 "name, or its label such as encoder)")
            named[name] = repo_id
        return cls(namespace, named, prefix or "")

    def target(self, folder: Path, label: str) -> str:
        return (self.named.get(folder.name) or self.named.get(label.split()[-1]) or self.named.get(label)
                or f"{self.namespace}/{self.prefix}{folder.name}")


def content_record(kind: str, pushed_hash: str, local_hash: str) -> str:
    return json.dumps({"kind": kind, "content_hash": pushed_hash, "local_hash": local_hash}, indent=2) + "\n"


def remote_content(repo_id: str, kind: str) -> tuple[str, dict | None] | None:
    """None where `repo_id` does not exist; else (its head revision, its ldt_content.json or None: not ldt's)."""
    from huggingface_hub import HfApi, hf_hub_download
    from huggingface_hub.errors import EntryNotFoundError, RepositoryNotFoundError

    repo_type = "dataset" if kind == "dataset" else "model"
    try:
        info = HfApi().repo_info(repo_id, repo_type=repo_type)
    except RepositoryNotFoundError:
        return None
    try:
        path = hf_hub_download(repo_id, CONTENT_FILE, repo_type=repo_type, revision=info.sha)
    except EntryNotFoundError:
        return info.sha, None
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        record = None
    return info.sha, record if isinstance(record, dict) else None


def free_repo_id(repo_id: str, kind: str, local_hash: str) -> str:
    """`repo_id` if it is free or already holds this content; else `repo_id-<hash prefix>` (checked in turn)."""
    for candidate in (repo_id, f"{repo_id}-{local_hash[:8]}", f"{repo_id}-{local_hash[:16]}"):
        remote = remote_content(candidate, kind)
        if remote is None or (remote[1] or {}).get("local_hash") == local_hash:
            return candidate
    return f"{repo_id}-{local_hash}"


def check_target(repo_id: str, kind: str, label: str, folder: Path, local_hash: str) -> tuple[str, dict] | None:
    """None: `repo_id` is free, push there. (revision, record): it already holds this content, reuse it.
    Another artefact there is refused, naming both and a free id."""
    remote = remote_content(repo_id, kind)
    if remote is None:
        return None
    revision, record = remote
    if record is not None and record.get("local_hash") == local_hash:
        return revision, record
    held = (f"another {record.get('kind', kind)} (content hash {str(record.get('local_hash'))[:12]}…)"
            if record is not None else "a repo ldt did not push")
    free = free_repo_id(repo_id, kind, local_hash)
    raise HubError(f"its {label} {folder} (content hash {local_hash[:12]}…) would go to {repo_id}, which holds {held}; "
                   f"refusing to overwrite it: name the input's repo with --input-repo {folder.name}={free} "
                   f"(or --inputs-prefix PREFIX)")


__all__ = ["CONTENT_FILE", "InputRepos", "content_record", "remote_content", "free_repo_id", "check_target"]
