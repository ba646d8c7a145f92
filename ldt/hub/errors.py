"""Hub errors and retries: which failures are transient (retried), and one line for each one that is not."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from ldt.core.errors import HubError

log = logging.getLogger("ldt.hub")
T = TypeVar("T")


@dataclass
class HubConfig:
    """Retry policy for the network calls of push and pull."""

    retries: int = 4  # attempts after the first, for 5xx / 429 / connection errors
    backoff_s: float = 1.0  # first wait; doubles every retry (1, 2, 4, 8 s)


DEFAULT_CONFIG = HubConfig()


class NotFoundError(HubError, FileNotFoundError):
    """No such folder, repo, revision, or cached copy; also a FileNotFoundError for callers that catch that."""


def offline() -> bool:
    from huggingface_hub import constants

    return bool(constants.HF_HUB_OFFLINE)


def one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:300]


def root_cause(err: BaseException) -> BaseException:
    """snapshot_download reports the HTTP error it met as the cause of a LocalEntryNotFoundError: look through it."""
    from huggingface_hub.errors import LocalEntryNotFoundError

    while isinstance(err, LocalEntryNotFoundError) and err.__cause__ is not None:
        err = err.__cause__
    return err


def status_of(err: BaseException) -> int | None:
    return getattr(getattr(err, "response", None), "status_code", None)


def is_transient(err: BaseException) -> bool:
    """Worth retrying: a connection failure, a timeout, a 5xx or a 429."""
    import httpx

    err = root_cause(err)
    if isinstance(err, (httpx.ConnectError, httpx.TimeoutException, httpx.RemoteProtocolError, httpx.ReadError,
                        httpx.WriteError)):
        return True
    status = status_of(err)
    return status is not None and (status >= 500 or status == 429)


def with_retries(fn: Callable[[], T], what: str, config: HubConfig | None = None) -> T:
    """Call fn, retrying transient HTTP errors (5xx, 429, connection) with exponential backoff."""
    config = config or DEFAULT_CONFIG
    for attempt in range(config.retries + 1):
        try:
            return fn()
        except Exception as err:  # noqa: BLE001 - only transient ones are retried, the rest re-raised
            if attempt == config.retries or not is_transient(err):
                raise
            wait = config.backoff_s * 2**attempt
            log.warning("%s: %s; retry %d/%d in %.1fs", what, one_line(err), attempt + 1, config.retries, wait)
            time.sleep(wait)
    raise AssertionError("unreachable")


def hub_error(err: BaseException, repo_id: str, repo_type: str, action: str) -> HubError:
    """Turn a huggingface_hub / httpx error into one line saying which of 401 / 403 / 404 / ... it was."""
    from huggingface_hub.errors import (
        EntryNotFoundError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    import httpx

    where = f"{repo_type} {repo_id!r}"
    cause = root_cause(err)
    status = status_of(cause)
    if isinstance(cause, RevisionNotFoundError):
        return NotFoundError(f"{action} {where}: revision not found on the Hub (404)")
    if isinstance(cause, EntryNotFoundError) and not isinstance(cause, LocalEntryNotFoundError):
        return NotFoundError(f"{action} {where}: file not found on the Hub (404)")
    if isinstance(cause, RepositoryNotFoundError):
        if status == 401:
            return NotFoundError(f"{action} {where}: not found or private (401: no token was accepted for it); "
                                 f"check the id, and set HF_TOKEN if the repo is private")
        return NotFoundError(f"{action} {where}: not found on the Hub (404); check the id and repo type, "
                             f"or whether your token can read it if it is private")
    if isinstance(cause, HfHubHTTPError) and status == 401:
        return HubError(f"{action} {where}: the Hub rejected the token (401: invalid or expired); "
                        f"check HF_TOKEN or run `hf auth login`")
    if isinstance(cause, HfHubHTTPError) and status == 403:
        return HubError(f"{action} {where}: forbidden (403): the token lacks permission "
                        f"(a read-only token, or a namespace it cannot write to)")
    if isinstance(cause, (OfflineModeIsEnabled, LocalEntryNotFoundError)) or offline():
        return NotFoundError(f"{action} {where}: not in the local Hub cache and HF_HUB_OFFLINE=1; "
                             f"with network, fetch it first: ldt pull {repo_id}")
    if isinstance(cause, HfHubHTTPError) and status is not None:
        return HubError(f"{action} {where}: Hub error {status}: {one_line(cause)}")
    if isinstance(cause, (httpx.RemoteProtocolError, httpx.ReadError, httpx.WriteError)):  # dropped mid-transfer
        again = "`ldt push`" if action == "pushing" else "command"
        return HubError(f"{action} {where}: the connection to the Hub was lost mid-transfer ({type(cause).__name__}), "
                        f"on every retry; the Hub takes only whole commits and ldt copies only whole folders: run the "
                        f"same {again} again")
    if is_transient(cause):  # connection refused / timed out, after the retries
        from huggingface_hub import constants

        return HubError(f"{action} {where}: cannot reach the Hub at {constants.ENDPOINT} "
                        f"({type(cause).__name__}); set HF_HUB_OFFLINE=1 to use only the local cache")
    return HubError(f"{action} {where}: {type(cause).__name__}: {one_line(cause)}")


def require_token() -> None:
    from huggingface_hub import get_token

    if not get_token():
        raise HubError("no Hub token: pushing needs one with write access; set HF_TOKEN or run `hf auth login`")


__all__ = ["HubError", "NotFoundError", "HubConfig", "DEFAULT_CONFIG", "with_retries", "hub_error", "is_transient",
           "offline", "require_token"]
