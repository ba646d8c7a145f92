"""ldt's exception family: library code raises these; only `ldt.cli.main.main` turns them into one line and exit 2.

Anything that is not an `LdtError` is a bug and keeps its traceback. Catch the narrowest class you can;
never catch a bare ValueError to re-raise it as a user error (that hides real bugs).
"""

from __future__ import annotations


class LdtError(Exception):
    """A problem with the user's input or environment; its message is one line naming the file/flag/column."""


class UsageError(LdtError):
    """A bad command-line argument or combination of arguments (names the flag)."""


class ConfigError(UsageError, ValueError):
    """A config value out of range, refused where it is defined (a config dataclass's `__post_init__`).

    A ValueError too, so callers that predate the family still catch it; a `run` need not re-wrap it.
    """


class ContractError(LdtError, ValueError):
    """A dataset or checkpoint that does not satisfy ldt's contract; the message names the problem.

    Subclasses ValueError for backward compatibility with callers that predate the family.
    """


class DataError(ContractError):
    """Data that has the right shape but wrong content: NaN/inf, an empty dataset, a corrupt file."""


class OutputFolderError(LdtError):
    """An --out folder (or file) that this verb may not write: made by another verb, or not by ldt."""


class HubError(LdtError):
    """A Hub id, revision, token or transfer problem."""


class NonFiniteLossError(LdtError):
    """Training produced a NaN/inf loss; the last good checkpoint is kept."""

    def __init__(self, step: int, what: str = "loss", where: str = ""):
        self.step = step
        super().__init__(f"non-finite {what} at step {step}{' (' + where + ')' if where else ''}; "
                         "training stopped, the last good checkpoint is kept")
