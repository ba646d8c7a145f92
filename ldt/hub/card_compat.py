"""The one work-around ldt applies to huggingface_hub: skip `RepoCard.validate` while lerobot pushes its card.

`RepoCard.validate` posts the card to the hard-coded public `https://huggingface.co/api/validate-yaml`
whatever HF_ENDPOINT says (checked in huggingface_hub 1.x, the line lerobot 0.6.1 pins: `<2.0`). So it fails
on any machine that cannot reach huggingface.co, and would send a private card to the public Hub from a
private endpoint. Nothing is lost by skipping it: `create_commit` validates every README.md it commits
against the configured endpoint anyway. Outside the checked versions the work-around is not applied.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

import huggingface_hub

CHECKED_MAJOR = 1  # the huggingface_hub major version whose RepoCard.validate was read (1.33.0)
log = logging.getLogger("ldt.hub")


def _applies() -> bool:
    try:
        major = int(huggingface_hub.__version__.split(".")[0])
    except ValueError:
        return False
    return major == CHECKED_MAJOR


class _DropMessage(logging.Filter):
    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def filter(self, record: logging.LogRecord) -> bool:
        return self.text not in record.getMessage()


@contextlib.contextmanager
def card_validation_by_commit() -> Iterator[None]:
    """Within the block, `RepoCard.validate` is a no-op (the commit validates the card instead)."""
    from huggingface_hub.repocard import RepoCard

    # the card commit is meant to be empty (see pushing.push_dataset): hush the client's warning about it
    hf_log = logging.getLogger("huggingface_hub.hf_api")
    quiet = _DropMessage("No files have been modified since last commit")
    hf_log.addFilter(quiet)
    original = RepoCard.__dict__.get("validate")
    patch = _applies() and original is not None
    if not patch:
        log.warning("huggingface_hub %s is not the checked %d.x: RepoCard.validate is left as it is",
                    huggingface_hub.__version__, CHECKED_MAJOR)
    try:
        if patch:
            RepoCard.validate = lambda self, repo_type=None: None
        yield
    finally:
        if patch:
            RepoCard.validate = original
        hf_log.removeFilter(quiet)
