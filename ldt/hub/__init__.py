"""Hub I/O: resolve `ID_OR_DIR[@REV]` arguments to local folders; `ldt push` and `ldt pull`.

One module per concern: `ids` (parsing, resolution), `errors` (error mapping, retries), `provenance` (the
inputs an artefact records and how a push re-points them), `pushing` (`ldt push`), `pulling` (`ldt pull`),
and `card_compat` (the one huggingface_hub work-around, version-checked).
This package re-exports the library half (ids and errors: `from ldt.hub import resolve_dataset`); the verbs
are leaves, imported from their own modules (`from ldt.cli.push import push`), so resolving an id never
imports the push path and its cards.
"""

from ldt.hub.errors import DEFAULT_CONFIG, HubConfig, HubError, NotFoundError, with_retries
from ldt.hub.ids import DATASET_TAG, Resolved, folder_kind, is_repo_id, parse_id, resolve_checkpoint, resolve_dataset

__all__ = ["DATASET_TAG", "DEFAULT_CONFIG", "HubConfig", "HubError", "NotFoundError", "Resolved", "folder_kind",
           "is_repo_id", "parse_id", "resolve_checkpoint", "resolve_dataset", "with_retries"]
