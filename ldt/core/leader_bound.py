"""Task processes of datatrove's local executor die with the ldt process that started them (the leader).

They are forked by multiprocess's forkserver, not by the leader, and every worker holds the forkserver's "alive"
pipe, so after `kill -9 <leader>` the forkserver waits on its workers and a worker's watch of its parent
(ldt.core.locks) never fires: a worker went on with its shard and finished it seconds later, racing the rerun for
the same folder (CI, stop 43). So the kernel ends both: the forkserver, which imports this module as a preload,
is killed when the leader exits, and each task (`bind_task`, from ldt.engine's shard step) is killed when the
forkserver exits (PR_SET_PDEATHSIG: no GIL needed, so a task inside a long C call dies too). The in-process
pools of collect and eval (spawned workers) bind theirs with `initializer`.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from pathlib import Path

from ldt.core.atomic import pid_alive

LEADER_ENV = "LDT_LEADER_PID"


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG


def alive(pid: int) -> bool:
    """False for a gone or zombie (killed, not yet reaped) process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:  # no procfs here: ask the kernel (a zombie then counts as alive)
        return pid_alive(pid)
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def preload_in_forkserver() -> None:
    """In the leader, before its first local executor starts the forkserver: the forkserver binds to it."""
    import multiprocess

    os.environ[LEADER_ENV] = str(os.getpid())
    multiprocess.set_forkserver_preload(["__main__", __name__])


def bind_task(leader: int) -> None:
    """In a task process: killed when its parent (the forkserver, or the leader itself for a spawned pool) exits;
    gone at once if the leader already is."""
    if leader == os.getpid():
        return
    _die_with_parent()
    if not alive(leader):
        os._exit(1)


def initializer(init):
    """`init` as a spawned pool's initializer (ProcessPoolExecutor) whose workers die with this process.

    Spawned, not forked, they never run the at-fork watch: after a kill of the leader an in-process collect's two
    workers went on rolling out episodes into its folder for half an hour."""
    return functools.partial(_init_bound, os.getpid(), init)


def _init_bound(leader: int, init, *args) -> None:
    bind_task(leader)
    init(*args)


def _bind_forkserver() -> None:
    leader = os.environ.get(LEADER_ENV)
    forkserver = any("forkserver import main" in a for a in sys.orig_argv)  # not some other child of the leader
    if leader and forkserver and int(leader) == os.getppid():
        _die_with_parent()
        if not alive(int(leader)):
            os._exit(1)


_bind_forkserver()  # imported as the forkserver's preload
