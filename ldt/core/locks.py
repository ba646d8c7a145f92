"""One writer per folder: an exclusive `fcntl.flock` on a lock file beside each `--out`, naming its holder.

Two `ldt` processes on one `--out` (two terminals, a re-submitted cluster job, one run resumed twice) would
interleave their saves; `ldt.core.runs.claim` takes this lock first, so the second is refused at once, naming the
first one's pid, verb and start time. The kernel drops a flock when its process dies, so a lock file left by a
`kill -9` names a dead holder and blocks nothing: the next run takes it over (once the workers the dead holder
forked, which share its lock, have died too: `DEAD_HOLDER_GRACE_S`). The lock file is the hidden
sibling `.NAME.ldt-lock` (beside, not inside, because encode/pull/merge swap a whole new folder into place).

Readers: a dataset folder a verb reads is held with a shared flock on `.NAME.ldt-publish` until the verb has
loaded it; `publishing` (collect's swap of a new copy into place) takes that lock exclusively, so a reader gets
the old copy whole or the new one, never a mix.

Scope: `ldt.cli.main.main` runs each verb inside `scope()`, which releases the locks the verb took when it returns.
Outside any scope (Python callers of the library functions) a lock is only checked, not kept, so a notebook
never holds a folder against the terminal beside it; wrap the calls in `with ldt.core.locks.scope():` to hold.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Iterator

from ldt.core.errors import OutputFolderError
from ldt.core.diskfull import DiskFullError

LOCK_TAG = ".ldt-lock"

_held: dict[str, int] = {}  # resolved folder -> fd of its locked file, in this process
_scopes: list[tuple[str, list[str]]] = []  # (command, folders it locked) of each open scope(), innermost last


def lock_path(folder: Path) -> Path:
    folder = Path(folder).resolve()
    return folder.parent / f".{folder.name}{LOCK_TAG}"


def holder(folder: Path) -> dict | None:
    """What the lock file of `folder` says about its (last) holder, or None."""
    try:
        data = json.loads(lock_path(folder).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _describe(info: dict | None) -> str:
    if not info:
        return "another process (it has not written its name yet)"
    host = f" on {info['host']}" if info.get("host") and info["host"] != socket.gethostname() else ""
    return f"pid {info.get('pid')}{host}, `{info.get('command', '?')}`, since {info.get('since', '?')}"


# A `kill -9` of a whole process group: the named holder is gone at once, but the workers it forked share its lock
# and take a moment longer to die (measured: ~40 ms on a loaded 2-core machine); the next run waits that out.
DEAD_HOLDER_GRACE_S = 10.0


def _dead_here(info: dict | None) -> bool:
    """True where the lock file names a process of this host that no longer exists."""
    if not info or not isinstance(info.get("pid"), int) or info.get("host") != socket.gethostname():
        return False
    try:
        os.kill(info["pid"], 0)
    except ProcessLookupError:
        return True
    except OSError:  # another user's live process
        pass
    return False


def _open_locked(path: Path, flag: str, folder: Path) -> int:
    """An fd of `path` holding its exclusive flock; OutputFolderError naming the holder if another has it."""
    give_up = None
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            info = holder(folder)
            if _dead_here(info):  # its dying workers still hold it: wait for them, not for a live writer
                give_up = give_up or time.monotonic() + DEAD_HOLDER_GRACE_S
                if time.monotonic() < give_up:
                    time.sleep(0.05)
                    continue
                raise OutputFolderError(
                    f"{flag} {folder}: pid {info['pid']}, which held it, has exited, but a process it started "
                    f"still holds it after {DEAD_HOLDER_GRACE_S:.0f} s (`fuser {path}` names it); stop that "
                    "process, or choose another folder") from None
            raise OutputFolderError(f"{flag} {folder}: in use by another ldt process ({_describe(info)}); "
                                    "wait for it to finish, or choose another folder") from None
        try:  # a holder that released (and unlinked) the file between our open and flock: take the new file
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def hold(folder: Path, flag: str = "--out") -> None:
    """Take `folder`'s lock for this process (re-entrant), or refuse naming the process that has it.

    Inside a `scope()` the lock is kept until the scope ends; outside one it is only checked.
    """
    key = str(Path(folder).resolve())
    if key in _held:
        return
    path = lock_path(folder)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = _open_locked(path, flag, Path(folder))
    except OSError as err:  # a read-only parent, a full disk: say so in one line, before any work
        if err.errno in (errno.ENOSPC, errno.EDQUOT):
            raise DiskFullError(f"{flag} {folder}: no space left on the device for its lock file {path.name}; "
                                "free some space and run the same command again") from None
        raise OutputFolderError(f"{flag} {folder}: cannot create its lock file {path} ({err.strerror})") from None
    if not _scopes:
        _drop(path, fd)
        return
    info = {"pid": os.getpid(), "host": socket.gethostname(), "command": _scopes[-1][0],
            "since": time.strftime("%Y-%m-%dT%H:%M:%S")}
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
    except OSError:  # a full disk: the lock holds all the same, only unnamed; the verb's own write says why
        pass
    _held[key] = fd
    _scopes[-1][1].append(key)


def _drop(path: Path, fd: int) -> None:
    """Unlink, then unlock: a process waiting on the old file sees it gone and opens the new one."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    os.close(fd)


def release(folder: Path) -> None:
    key = str(Path(folder).resolve())
    fd = _held.pop(key, None)
    if fd is not None:
        _drop(lock_path(Path(key)), fd)


@contextlib.contextmanager
def scope(command: str | None = None) -> Iterator[None]:
    """Hold every lock taken inside the block until it ends (`ldt.cli.main.main` wraps each verb in one).

    `command` is what the lock file names as its holder (default: this process's command line).
    """
    _scopes.append((command or " ".join(sys.argv), []))
    try:
        yield
    finally:
        for key in reversed(_scopes.pop()[1]):
            release_read(Path(key[5:])) if key.startswith("read:") else release(Path(key))


# ---- readers and the publish: a dataset republished in place (collect) is read whole, old or new ---------------
# A reader takes a shared flock on `.NAME.ldt-publish` before it opens anything of NAME and drops it once it has
# read what it needs (trainers: after loading the data; other verbs: when they return); `publishing` takes it
# exclusively for the renames that swap a new copy in. So a reader never sees half of each copy, and a publish
# waits at most for the readers' loading, never for their training.

PUBLISH_TAG = ".ldt-publish"
_reading: dict[str, int] = {}  # resolved folder -> fd holding a shared flock on its publish lock


def publish_lock_path(folder: Path) -> Path:
    folder = Path(folder).resolve()
    return folder.parent / f".{folder.name}{PUBLISH_TAG}"


def _flock(path: Path, mode: int) -> int:
    """An fd of `path` holding flock `mode` (blocking unless LOCK_NB), on the file that is at `path` now."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, mode)
        except OSError:
            os.close(fd)
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # the last holder removed it meanwhile: lock the new one


def _unlock(path: Path, fd: int) -> None:
    """Drop a flock, removing the lock file when no other process holds or awaits it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
    except OSError:
        pass  # someone else holds it: they remove it
    finally:
        os.close(fd)


def read_lock(folder: Path) -> None:
    """Hold `folder` against a republish while this verb reads it (inside a `scope()`; re-entrant)."""
    key = str(Path(folder).resolve())
    if not _scopes or key in _reading:
        return
    try:
        fd = _flock(publish_lock_path(folder), fcntl.LOCK_SH)  # waits only while a publish renames
    except OSError:
        return  # a read-only place (the Hub cache, a mount): nothing there is republished by ldt
    _reading[key] = fd
    _scopes[-1][1].append("read:" + key)


def release_read(folder: Path) -> None:
    """The reader has what it needs in memory: a publish may swap the folder now."""
    key = str(Path(folder).resolve())
    fd = _reading.pop(key, None)
    if fd is not None:
        _unlock(publish_lock_path(Path(key)), fd)


@contextlib.contextmanager
def publishing(folder: Path) -> Iterator[None]:
    """Swap a new copy of `folder` in inside this block: it waits for the current readers to finish loading."""
    release_read(folder)  # this process reading it too would wait on itself
    path = publish_lock_path(folder)
    try:
        fd = _flock(path, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        print(f"ldt: {folder}: waiting for the ldt processes reading it to finish loading before publishing",
              file=sys.stderr, flush=True)
        fd = _flock(path, fcntl.LOCK_EX)
    try:
        yield
    finally:
        _unlock(path, fd)

# ---- forked workers: a sharded verb's forked children (datatrove's local executor) --------------------------------
# A forked child inherits the fds of the leader's locks, and a flock lasts while any of them is open: a child that
# outlived a killed leader (kill -9 of the verb's pid) kept its --out locked for minutes. So every forked child lets
# go of its copies at once (the leader's own hold is untouched: the flock stays while the leader's fd is open), and
# exits once the leader is gone, rather than writing on into a folder that a rerun now owns.
def _after_fork_in_child() -> None:
    for fd in [*_held.values(), *_reading.values()]:
        with contextlib.suppress(OSError):
            os.close(fd)
    _held.clear()
    _reading.clear()
    _scopes.clear()
    parent = os.getppid()

    def watch() -> None:  # a forkserver's worker: ldt.core.leader_bound
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)  # the leader died: no cleanup to run in a half-done worker; the rerun redoes its shard

    threading.Thread(target=watch, name="ldt-leader-watch", daemon=True).start()


os.register_at_fork(after_in_child=_after_fork_in_child)


__all__ = ["hold", "release", "scope", "holder", "lock_path", "LOCK_TAG", "read_lock", "release_read", "publishing",
           "publish_lock_path"]
