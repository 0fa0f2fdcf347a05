"""Inter-process locks on a file with ``flock(2)``: the per-key build locks and the latest index's.

Why not the ``filelock`` package: importing it registers at-fork handlers that cost every
fork of the runner about 4 ms of CPU (measured: fork + exit of the runner 1.2 ms without it,
5 ms with it), and one acquisition runs about 3 ms of Python (settings objects, a directory
probe, ``inspect.signature``). A unit is a fork and one acquisition, so it was a fifth of
the engine's cost per unit. The lock itself is the same: an exclusive ``flock`` on
``<path>``, a file that is never removed (so every waiter locks the same inode), released by
the kernel when the holder's open file goes, i.e. when it dies. ``filelock.FileLock`` on the
same path takes the same lock, so a run of an older palmcast and a run of this one exclude
each other.

A lock is not re-entrant: a second ``acquire`` of the same path in one process, through
another ``Lock`` object, waits for the first (flock locks belong to open files). The
engine never does that: a worker holds at most one key's lock, the runner none.
"""

from __future__ import annotations

import fcntl
import os
import time
from typing import Any


class LockTimeout(TimeoutError):
    """The lock is held by someone else and the timeout ran out."""


class Lock:
    """An exclusive ``flock`` on ``path`` (created if missing, never removed)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.fd = -1

    def acquire(self, timeout: float | None = None, poll: float = 0.05) -> Lock:
        """Take the lock; wait at most ``timeout`` seconds (None: as long as it takes, 0: not at all).

        A blocking wait is one ``flock`` call: a signal whose handler raises (Ctrl-C) ends it.
        """
        if self.fd >= 0:
            raise RuntimeError(f"{self.path}: lock already held by this object")
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            if timeout is None:
                fcntl.flock(fd, fcntl.LOCK_EX)
            else:
                deadline = time.monotonic() + timeout
                while True:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                        break
                    except BlockingIOError:
                        if time.monotonic() >= deadline:
                            raise LockTimeout(f"{self.path}: held by another process") from None
                        time.sleep(poll)
        except BaseException:
            os.close(fd)
            raise
        self.fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (closing the file drops the flock); a no-op when not held."""
        fd, self.fd = self.fd, -1
        if fd >= 0:
            os.close(fd)

    @property
    def is_locked(self) -> bool:
        return self.fd >= 0

    def __enter__(self) -> Lock:
        if self.fd < 0:
            self.acquire()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()
