"""Pulling a dataset or checkpoint from the Hub into a folder, verified against the snapshot's hashes."""

from __future__ import annotations

import shutil
from pathlib import Path

from ldt.core.errors import UsageError
from ldt.hub.errors import HubError, NotFoundError, hub_error, offline, with_retries
from ldt.hub.ids import Resolved, download, is_repo_id, parse_id
from ldt.core.atomic import atomic_dir
from ldt.data.contracts import sha256_file
from ldt.core.runs import MARKER, claim, write_marker



def pull(spec: str, out: str | Path | None = None, revision: str | None = None,
         repo_type: str | None = None) -> Resolved:
    """Fetch `ID[@REV]` into the cache (so offline use of the id works later), and copy it to `out` if given."""
    repo_id, at_rev = parse_id(spec)
    if not is_repo_id(repo_id):
        raise UsageError(f"{spec!r} is not a Hub id (namespace/name[@revision])")
    if revision and at_rev and revision != at_rev:
        raise UsageError(f"two revisions given: {spec!r} and --revision {revision}")
    revision = revision or at_rev
    if out is not None:  # --out is owned (ldt.core.runs): refused unless missing or empty, before any download
        claim(Path(out), "pull", resume=False, create=False)
    if repo_type is None:
        repo_type = guess_repo_type(repo_id)
    resolved = download(repo_id, repo_type, revision)
    if not offline():  # a download cut or garbled on the way is refused here, before anything reaches --out
        verify_snapshot(repo_id, repo_type, Path(resolved.root), resolved.revision)
    if out is None:
        return resolved

    # the cache holds symlinks into its blob store; the copy gets the files themselves, in a temporary
    # sibling renamed into place (a failed copy leaves nothing at --out)
    with atomic_dir(Path(out)) as tmp:
        shutil.copytree(resolved.root, tmp, symlinks=False, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns(MARKER))
        write_marker(tmp, "pull")
    return Resolved(repo_id=repo_id, root=Path(out).resolve(), revision=resolved.revision, local=False)


def _git_blob_sha1(path: Path) -> str:
    import hashlib

    data = path.read_bytes()
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def verify_snapshot(repo_id: str, repo_type: str, root: Path, revision: str) -> None:
    """Check every file of a downloaded snapshot against the Hub's own hash of it at `revision`.

    huggingface_hub checks a download's size only; a file of the right size with wrong bytes (a broken
    proxy, a bad disk) would be copied as is. The Hub lists each file's git blob sha1, and the sha256 of
    LFS files. A file that fails is removed from the cache, so the same `ldt pull` fetches it again.
    """
    from huggingface_hub import HfApi
    from huggingface_hub.hf_api import RepoFile

    where = f"pulling {repo_type} {repo_id!r}"
    try:
        entries = with_retries(lambda: list(HfApi().list_repo_tree(repo_id, repo_type=repo_type, revision=revision,
                                                                    recursive=True)), f"file list of {repo_id}")
    except Exception as err:  # noqa: BLE001 - mapped to one line naming the cause
        raise hub_error(err, repo_id, repo_type, "pulling") from err
    for entry in (e for e in entries if isinstance(e, RepoFile)):
        path = root / entry.path
        if not path.is_file():
            raise HubError(f"{where}: {entry.path} is missing from the download; run the same `ldt pull` again")
        got, want = ((sha256_file(path), entry.lfs.sha256) if entry.lfs else (_git_blob_sha1(path), entry.blob_id))
        if got != want:
            blob = path.resolve()
            path.unlink()
            blob.unlink(missing_ok=True)
            raise HubError(f"{where}: {entry.path} does not match the Hub's hash ({got[:12]}… vs {want[:12]}…), "
                           "a download garbled on the way; it was dropped from the cache and nothing was copied: "
                           "run the same `ldt pull` again")


def guess_repo_type(repo_id: str) -> str:
    """An id alone does not say dataset or model: take the one that exists (in the cache when offline)."""
    from huggingface_hub import HfApi, constants
    from huggingface_hub.errors import RepositoryNotFoundError

    if offline():
        for repo_type in ("dataset", "model"):
            folder = Path(constants.HF_HUB_CACHE) / f"{repo_type}s--{repo_id.replace('/', '--')}"
            if folder.is_dir():
                return repo_type
        raise NotFoundError(f"pulling {repo_id!r}: not in the local Hub cache and HF_HUB_OFFLINE=1; "
                            f"with network, fetch it first: ldt pull {repo_id}")
    api = HfApi()
    for repo_type in ("dataset", "model"):
        try:
            with_retries(lambda: api.repo_info(repo_id, repo_type=repo_type), f"info of {repo_id}")
            return repo_type
        except RepositoryNotFoundError as err:
            last = err
        except Exception as err:  # noqa: BLE001 - 401 bad token, 403, 5xx after retries
            raise hub_error(err, repo_id, repo_type, "pulling") from err
    raise hub_error(last, repo_id, "dataset or model", "pulling")


