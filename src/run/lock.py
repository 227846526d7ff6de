"""A run owns its folder for its whole life: an OS lock on `<run folder>/.run.lock`.

`claim(run_dir)` takes an exclusive `fcntl.flock` on the folder's lock file and writes the
owner (pid, host, start time) into it; a second process that tries to claim the folder is
refused with one line naming that owner (RunError), before it writes anything there. The
kernel drops the lock when its process ends, however it ends (SIGKILL, a crash, the OOM
killer), so a lock file left behind by a killed run is not held: the next claim takes it
over (with a note naming the run that was killed), and `resume=true` / `overwrite=true`
proceed as for any folder. A clean release empties the file, so a non-empty lock file that
nobody holds is the mark of a run that did not end.

The lock file itself is never deleted (deleting it would let two processes lock two
different files of the same name). It is not evidence of a run (src.run.guard.EVIDENCE):
a fresh run into a folder that holds only a stale lock is as welcome as into an empty one.

Within one process a claim is re-entrant (the Hydra callback src.run.guard.RunFolderGuard
claims before Hydra writes `.hydra/`, and src.train.run claims again for in-process callers).
The other ranks of a DDP run (LOCAL_RANK or NODE_RANK set and not 0) share their rank 0's
claim and do not lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import time
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path

from src.run.load import RunError

LOCK_FILE = ".run.lock"
# How long a refused claim waits for the owner to have written its pid (it locks first).
OWNER_WAIT_S = 1.0

_HELD: dict[str, int] = {}  # resolved run folder -> the descriptor holding its lock


def lock_file(run_dir: str | Path) -> Path:
    """The lock file of a run folder."""
    return Path(run_dir) / LOCK_FILE


def _key(run_dir: str | Path) -> str:
    return str(Path(run_dir).resolve())


def held(run_dir: str | Path) -> bool:
    """Whether this process holds run_dir's lock."""
    return _key(run_dir) in _HELD


def other_rank() -> bool:
    """Whether this process is a DDP rank other than the launching rank 0 (Lightning's
    launcher sets LOCAL_RANK / NODE_RANK for the processes it starts)."""
    return any(os.environ.get(name, "0") not in ("", "0") for name in ("LOCAL_RANK", "NODE_RANK"))


def not_writable(path: Path) -> str | None:
    """Why a run cannot write in the existing folder `path` (None: it can). os.access, so the
    answer is the kernel's for this user (root may write anywhere but on a read-only mount)."""
    if os.access(path, os.W_OK | os.X_OK):
        return None
    return f"{path} is not writable by this user (mode {path.stat().st_mode & 0o777:o})"


def _read(fd: int) -> str:
    return os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()


def _owner(fd: int) -> str:
    """The owner written in a held lock file; waits up to OWNER_WAIT_S for it to appear."""
    deadline = time.monotonic() + OWNER_WAIT_S
    text = _read(fd)
    while not text and time.monotonic() < deadline:
        time.sleep(0.05)
        text = _read(fd)
    return text or "pid unknown: it has not written its pid yet"


def _open(run_dir: Path, create: bool) -> int | None:
    """The lock file's descriptor (None: run_dir does not exist and create is false)."""
    if not run_dir.exists():
        if not create:
            return None
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunError(f"cannot create the run folder {run_dir}: {e.strerror}") from None
    if not run_dir.is_dir():
        raise RunError(f"{run_dir} is not a folder: choose another hydra.run.dir")
    problem = not_writable(run_dir)
    if problem is None:
        try:
            return os.open(lock_file(run_dir), os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            if e.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise
            problem = f"{lock_file(run_dir)}: {e.strerror}"
    raise RunError(f"{problem}: a run writes its config, checkpoint and metrics there; fix "
                   "the permissions or choose another hydra.run.dir")


def claim(run_dir: str | Path, create: bool = True) -> str | None:
    """Take run_dir's lock for this process (re-entrant). Returns a note to print when it
    takes over the lock of a run that did not end (killed), else None.

    RunError (one line) when another process holds the folder (naming its pid and host) or
    the folder is not writable. create: make run_dir when it does not exist (false: a
    missing folder is left missing, and nothing is locked)."""
    run_dir = Path(run_dir)
    if held(run_dir) or other_rank():
        return None
    fd = _open(run_dir, create)
    if fd is None:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = _owner(fd)
        os.close(fd)
        raise RunError(f"{run_dir} is in use by another run ({owner}); two runs in one folder "
                       "would mix their files: wait for it to end, stop it, or choose another "
                       "hydra.run.dir") from None
    stale = _read(fd)
    os.ftruncate(fd, 0)
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since {started}\n".encode(), 0)
    _HELD[_key(run_dir)] = fd
    if not stale:
        return None
    return (f"note: {run_dir} was held by a run that did not end ({stale}: killed?); its lock "
            "was stale and is taken over")


def release(run_dir: str | Path) -> None:
    """Give run_dir's lock back (empties the lock file); a no-op when this process does not
    hold it."""
    fd = _HELD.pop(_key(run_dir), None)
    if fd is None:
        return
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
    os.close(fd)  # closing the last descriptor drops the flock


@contextlib.contextmanager
def holding(run_dir: str | Path, create: bool = True) -> Iterator[None]:
    """The body runs with run_dir's lock held; released at the end only when this call took
    it (an outer claim, e.g. the Hydra callback's, keeps it)."""
    mine = not held(run_dir) and not other_rank()
    note = claim(run_dir, create)
    if note:
        print(note, flush=True)
    try:
        yield
    finally:
        if mine:
            release(run_dir)
