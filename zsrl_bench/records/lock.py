"""A per-run lock so that two launchers (or two shells) never train the same run at once.

An exclusive ``flock`` on ``<run_dir>/.lock``: released by the kernel when the process dies, so a
killed run never leaves a stale lock. (Needs a filesystem with working flock; on NFS without
lock support, launch each grid from one place.)
"""

from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path
from types import TracebackType

from zsrl_bench.core.errors import UserError


class RunLocked(UserError):
    """Another process holds the run's lock."""


class RunLock:
    """``with RunLock(run_dir):`` holds the lock for the block; raises RunLocked if taken."""

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise RunLocked(f"{self.path.parent} is being trained by {holder}; wait for it or "
                            f"stop that process") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def is_locked(run_dir: str | Path) -> bool:
    """Whether some process holds ``run_dir``'s lock right now."""
    path = Path(run_dir) / ".lock"
    if not path.is_file():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing also drops a lock we just took
    return False
