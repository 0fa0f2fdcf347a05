"""The signatures of many files at once, on several cores when there are enough of them.

A warm ``status`` vouches for every file it reuses: each input file, and each output
file of each stored artifact it calls up to date, is ``stat``-ed and compared with what
was recorded (an in-place edit with its size and mtime restored changes only the file's
ctime, so nothing coarser can stand for it). One ``stat`` costs 4–5 µs on a small VM,
nearly all of it in the kernel, and a full-scale download holds 145,000 files. Python
threads do not help: the GIL changes hands on every call and two threads measured
slower than one. So a large batch is split between forked children, one per core,
each ``stat``-ing a share of the directories and sending back the packed signatures
through a pipe; the parent does its own share meanwhile.

A child is forked only where that is safe and worth it: on Linux, from a process with
one thread (``/proc/self/task``: a fork beside other threads could inherit a lock that
one of them holds), and for at least ``PARALLEL_MIN_FILES`` files.
``PALMCAST_STAT_WORKERS`` caps the number of processes (``1``: never fork). A child
that fails for any reason only costs time: its share is done again in the parent. A child
never runs the caller's code: it leaves with ``os._exit``, and signals are blocked across the
fork and reset to their default actions in the child (a Ctrl-C ends it).
"""

from __future__ import annotations

import marshal
import os
from array import array

PARALLEL_MIN_FILES = 4000  # below this a fork (1–2 ms) and the pipe cost more than they save
MAX_WORKERS = 4

Batch = list[tuple[str, tuple[str, ...]]]  # (directory, names of files in it)
observe = None  # set by evidence.py while a command is recorded: told every batch signed here
_stat = os.stat  # the real one: evidence.py wraps os.stat while recording, and is told of batches instead


def sig_bytes(full: str, names: tuple[str, ...]) -> bytes:
    """The packed int64 (size, mtime_ns, inode, ctime_ns) of each of ``names`` in directory ``full``
    (symlinks followed); raises OSError if one is missing, OverflowError for a value beyond int64."""
    flat: list[int] = []
    ext = flat.extend
    st = _stat
    fd = os.open(full, os.O_RDONLY | os.O_DIRECTORY)
    try:
        for n in names:  # relative to the open directory: the kernel resolves one name, not the whole path
            s = st(n, dir_fd=fd)
            ext((s.st_size, s.st_mtime_ns, s.st_ino, s.st_ctime_ns))
    finally:
        os.close(fd)
    return array("q", flat).tobytes()


def _one(full: str, names: tuple[str, ...]) -> bytes | None:
    try:
        return sig_bytes(full, names)
    except (OSError, OverflowError, ValueError):
        return None


def _serial(batch: Batch) -> list[bytes | None]:
    return [_one(d, n) for d, n in batch]


def workers_for(files: int) -> int:
    """How many processes ``many`` uses for ``files`` files (1: this process alone)."""
    if files < PARALLEL_MIN_FILES or not hasattr(os, "fork"):
        return 1
    try:
        cap = int(os.environ.get("PALMCAST_STAT_WORKERS", MAX_WORKERS))
    except ValueError:
        cap = MAX_WORKERS
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return 1
    if not _single_threaded():
        return 1
    return max(1, min(cap, cpus, MAX_WORKERS, files // (PARALLEL_MIN_FILES // 2)))


def _single_threaded() -> bool:
    """Whether this process has one thread (Linux); False where that cannot be told."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


def _shares(batch: Batch, n: int) -> tuple[list[Batch], list[int]]:
    """``batch`` cut into ``n`` runs of about equal file counts, a large directory's names split
    between runs; and, per piece in run order, the index of the batch item it belongs to."""
    total = sum(len(names) for _, names in batch)
    per = -(-total // n)  # ceiling: every run but the last holds this many files
    shares: list[Batch] = [[]]
    owner: list[int] = []
    room = per
    for i, (d, names) in enumerate(batch):
        start = 0
        while True:
            take = names[start:start + room]
            if take or not names:
                shares[-1].append((d, take))
                owner.append(i)
            start += len(take)
            room -= len(take)
            if room == 0 and len(shares) < n:
                shares.append([])
                room = per if len(shares) < n else total  # the last run takes whatever is left
            if start >= len(names):
                break
    return [sh for sh in shares if sh], owner


def many(batch: Batch) -> list[bytes | None]:
    """``sig_bytes`` of each (directory, names) of ``batch``, in order; None where a file or the
    directory could not be ``stat``-ed (the caller then looks again, one by one)."""
    if observe is not None:
        observe(batch)
    n = workers_for(sum(len(names) for _, names in batch))
    if n <= 1:
        return _serial(batch)
    shares, owner = _shares(batch, n)
    if len(shares) < 2:
        return _serial(batch)
    children: list[tuple[int, int]] = []  # (pid, read end)
    try:
        for share in shares[1:]:
            children.append(_fork(share))
        pieces = _serial(shares[0])
        for (pid, r), share in zip(children, shares[1:], strict=True):
            pieces.extend(_receive(r, pid, share))
    finally:
        for pid, r in children:
            try:
                os.close(r)
            except OSError:
                pass
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:
                pass
    out: list[list[bytes | None]] = [[] for _ in batch]
    for i, piece in zip(owner, pieces, strict=True):
        out[i].append(piece)
    return [None if any(p is None for p in ps) else b"".join(ps) for ps in out]  # type: ignore[arg-type]


def _fork(share: Batch) -> tuple[int, int]:
    """A child that stats ``share`` and writes the marshalled signatures to a pipe: (pid, read end).

    Signals are blocked across the fork: a Ctrl-C landing in the child before it has reset the
    handlers would otherwise raise in a copy of the caller and run its cleanup there. The child
    takes the default actions (a signal ends it; its share is then done in the parent)."""
    import signal

    stop = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    r, w = os.pipe()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, stop)
    pid = -1
    try:
        pid = os.fork()
        if pid == 0:  # the child: leave without running any of the caller's cleanup
            code = 1
            try:
                for s in stop:
                    signal.signal(s, signal.SIG_DFL)
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
                os.close(r)
                view = memoryview(marshal.dumps(_serial(share)))
                while view:
                    view = view[os.write(w, view):]
                code = 0
            finally:
                os._exit(code)
    except BaseException:
        os.close(r)
        raise
    finally:
        if pid != 0:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        os.close(w)
    return pid, r


def _receive(r: int, pid: int, share: Batch) -> list[bytes | None]:
    chunks = []
    while True:
        b = os.read(r, 1 << 20)
        if not b:
            break
        chunks.append(b)
    try:
        got = marshal.loads(b"".join(chunks))
        if got.__class__ is list and len(got) == len(share) and all(g is None or g.__class__ is bytes for g in got):
            return got
    except (ValueError, EOFError, TypeError):
        pass
    return _serial(share)  # the child died or sent something else: do its share here
