"""Third-party imports that print into ldt's output at import time, made quiet once per process.

stable-baselines3 imports the old `gym` when it is installed (d3rlpy, the `ldt[peers]` extra, needs it), and
gym 0.26 prints "Gym has been unmaintained since 2022 ..." to stderr on import: a banner about a library ldt
never calls, twice per `ldt eval` of a PPO policy (the verb and its worker). Importing it here first, with
stderr captured, leaves it in `sys.modules` so the later imports print nothing.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import sys

VERBOSE_ENV = "LDT_VERBOSE"  # set by `ldt VERB -v`; the verb's worker processes inherit it


def is_verbose() -> bool:
    return os.environ.get(VERBOSE_ENV, "") not in ("", "0")


def quiet_video_logs() -> None:
    """FFmpeg's and SVT-AV1's own lines off (errors stay), unless `-v`.

    lerobot hands logging back to FFmpeg's default callback around every video it opens or writes, and that
    callback prints at FFmpeg's global level (INFO): "Auto-inserting h264_mp4toannexb bitstream filter" and
    "moving the moov atom" on every merge. SVT-AV1 prints its "Svt[info]" banner per encoder; it reads
    SVT_LOG (1 = errors) when an encoder starts, and worker processes inherit it.
    """
    if is_verbose():
        return
    os.environ.setdefault("SVT_LOG", "1")
    if importlib.util.find_spec("av") is None:
        return
    import av.logging

    av.logging.set_libav_level(av.logging.ERROR)


def quiet_gym() -> None:
    """Import the old `gym` (if installed and not yet imported) with its import-time notice swallowed."""
    if "gym" in sys.modules or importlib.util.find_spec("gym") is None:
        return
    with contextlib.redirect_stderr(io.StringIO()):
        import gym  # noqa: F401


_QUIET = False


def quiet_d3rlpy():
    """Import d3rlpy without gym 0.26's import-time banner, and keep its per-call info logs off the console."""
    import logging

    global _QUIET
    if "d3rlpy" not in sys.modules:
        with contextlib.redirect_stderr(io.StringIO()):  # gym (a d3rlpy dependency) prints a notice on import
            import d3rlpy  # noqa: F401
    if not _QUIET:
        import structlog

        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
        _QUIET = True
    return sys.modules["d3rlpy"]


@contextlib.contextmanager
def quiet_lerobot_bars(verbose: bool = False):
    """Within: lerobot's dataset tools draw no progress bars ("Processing data files", "Copying ... videos",
    "Validate all meta data", "Copy data and videos"); ldt's verb says what it did when it is done. `verbose`
    keeps them (as does `ldt VERB -v`). Only those two modules' `tqdm` names are swapped, so ldt's own bars are
    left alone."""
    if verbose or is_verbose():
        yield
        return
    import functools

    import tqdm as tqdm_module
    from lerobot.datasets import aggregate, dataset_tools

    quiet = functools.partial(tqdm_module.tqdm, disable=True)
    saved = (dataset_tools.tqdm, aggregate.tqdm)
    dataset_tools.tqdm = quiet
    aggregate.tqdm = type("QuietTqdm", (), {"tqdm": staticmethod(quiet)})  # aggregate calls `tqdm.tqdm(...)`
    try:
        yield
    finally:
        dataset_tools.tqdm, aggregate.tqdm = saved


__all__ = ["VERBOSE_ENV", "quiet_gym", "quiet_d3rlpy", "quiet_lerobot_bars", "quiet_video_logs", "is_verbose"]
