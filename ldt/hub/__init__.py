"""Hub I/O: resolve `ID_OR_DIR[@REV]` arguments to local folders; `ldt push` and `ldt pull`.

One module per concern: `ids` (parsing, resolution), `errors` (error mapping, retries), `provenance` (the
inputs an artefact records and how a push re-points them), `pushing` (`ldt push`), `pulling` (`ldt pull`),
and `card_compat` (the one huggingface_hub work-around, version-checked).
`from ldt.hub import resolve_dataset, push, ...` keeps working for every name below.
"""

from ldt.hub.errors import DEFAULT_CONFIG, HubConfig, HubError, NotFoundError, with_retries
from ldt.hub.ids import DATASET_TAG, Resolved, folder_kind, is_repo_id, parse_id, resolve_checkpoint, resolve_dataset
from ldt.hub.pulling import pull
from ldt.hub.pushing import LOCAL_ONLY_DIRS, PushResult, push, push_checkpoint, push_dataset

__all__ = ["DATASET_TAG", "DEFAULT_CONFIG", "HubConfig", "HubError", "NotFoundError", "PushResult", "Resolved",
           "LOCAL_ONLY_DIRS", "folder_kind", "is_repo_id", "parse_id", "pull", "push", "push_checkpoint",
           "push_dataset", "resolve_checkpoint", "resolve_dataset", "with_retries"]
