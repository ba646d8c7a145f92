"""Progress bars that suit where they are written: tqdm's bar on a terminal, plain lines in a log.

Off a terminal (a log file, CI, a datatrove task log) tqdm redraws its bar with carriage returns, so a
three-hour training leaves one line of megabytes that `tail` cannot read. There a bar writes one whole
line every LDT_PROGRESS_SECONDS (60 by default) and one when it ends. tqdm has no such mode of its own
(its `mininterval` still writes carriage returns), hence the small stream below.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Iterable

ENV_SECONDS = "LDT_PROGRESS_SECONDS"


class _Lines:
    """A text stream for tqdm that turns each redraw into one line (the bar's own text, no carriage returns)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> int:
        line = text.replace("\r", "").strip()
        if line:  # tqdm also writes bare clears and newlines: they carry nothing here
            self.stream.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return False

    @property
    def encoding(self) -> str:
        return getattr(self.stream, "encoding", None) or "utf-8"


def on_terminal(stream=None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or stand-in stream
        return False


def progress_bar(iterable: Iterable | None = None, **kwargs: Any):
    """`tqdm(iterable, **kwargs)` on a terminal; elsewhere the same bar as a plain line every
    LDT_PROGRESS_SECONDS seconds (and at its end). Takes tqdm's own arguments."""
    stream = kwargs.pop("file", None) or sys.stderr
    if on_terminal(stream):
        from tqdm import tqdm

        return tqdm(iterable, file=stream, **kwargs)
    seconds = float(os.environ.get(ENV_SECONDS, "60"))
    kwargs.pop("dynamic_ncols", None)
    kwargs.update(file=_Lines(stream), mininterval=seconds, maxinterval=max(seconds, 1.0), ncols=100, ascii=True)
    return _log_bar_class()(iterable, **kwargs)


def _log_bar_class():
    """tqdm whose postfix and description wait for the next periodic line: tqdm redraws at once on each
    `set_postfix` (refresh=True by default), which in a log is a line per update again."""
    from tqdm import tqdm

    class LogBar(tqdm):
        def set_postfix(self, ordered_dict=None, refresh=True, **kwargs):
            super().set_postfix(ordered_dict, refresh=False, **kwargs)

        def set_postfix_str(self, s="", refresh=True):
            super().set_postfix_str(s, refresh=False)

        def set_description(self, desc=None, refresh=True):
            super().set_description(desc, refresh=False)

    return LogBar


__all__ = ["ENV_SECONDS", "on_terminal", "progress_bar"]
