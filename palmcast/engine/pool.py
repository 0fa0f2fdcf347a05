"""Reusable forked workers for the local executor: one process builds unit after unit.

Forking a worker per unit cost about 4.5 ms of CPU on the 2-core VM (the fork, the
child's copy-on-write faults, its exit), most of the 5 ms a unit may cost. A pool
worker is forked from the runner once and then serves jobs sent over a pipe, each
with ``worker.serve`` as before. What keeps a unit independent of the units before
it in the same process:

- after each unit the worker puts back the process state a stage can change through
  the modules it shares with the runner (``UnitState``): directory, environment,
  umask, ``sys.path``, the standard streams and file descriptors 0-2, signal
  handlers, logging, warnings filters, the recursion limit, the socket timeout;
- it is reused only while it stays *clean* (``Baseline.dirty``): the unit imported
  no module the runner had not loaded (a stage that imports numpy, torch or its
  own library gets a fresh process next time, exactly as before the pool), and
  left no thread, child process, timer or open file descriptor behind;
- a unit that failed or was interrupted ends the process (as does a stage that
  calls ``os._exit`` or crashes); the runner forks a new one for the next unit.

So only state a stage changes inside a module the runner had already imported
(the standard library's, the engine's), other than the above, can reach the next
unit of the same worker. ``PALMCAST_WORKER_REUSE=0`` gives every unit a fresh
fork again.

Protocol: the runner writes one JSON job per line to the worker's job pipe; the
worker answers one line per job on its result pipe, ``{"rc", "retire", "result"}``
(``result`` is ``worker.build``'s result record; ``retire``, why the worker exits after
this unit, or null). EOF on the job pipe ends the
worker; EOF on the result pipe without an answer means the worker died.
"""

from __future__ import annotations

import _signal
import json
import logging
import os
import signal
import sys
import threading
from typing import Any

REUSE_ENV = "PALMCAST_WORKER_REUSE"
# Plain ints and the C-level getsignal: the ``signal`` module's wrappers build an enum per call
# (0.3 ms a unit for the 62 signals).
_SIGNALS = sorted(int(s) for s in signal.valid_signals())
_getsignal = _signal.getsignal


def _environ() -> dict[Any, Any]:
    """A copy of the environment, cheaply (``os.environ._data`` is its bytes mapping in CPython)."""
    data = getattr(os.environ, "_data", None)
    return dict(data) if isinstance(data, dict) else dict(os.environ)


def reuse_enabled() -> bool:
    return os.environ.get(REUSE_ENV, "1") != "0"


def _fds() -> set[str] | None:
    try:
        return set(os.listdir("/proc/self/fd"))
    except OSError:  # no /proc: fd leaks go unseen
        return None


class Baseline:
    """What a clean worker looks like: the runner's modules, threads and file descriptors."""

    def __init__(self) -> None:
        self.modules = set(sys.modules)
        self.threads = threading.active_count()
        self.fds = _fds()

    def dirty(self) -> str | None:
        """Why this process may not serve another unit (None: it may)."""
        if len(sys.modules) != len(self.modules) or not self.modules.issuperset(sys.modules):
            new = sorted(set(sys.modules) - self.modules)
            return f"imported {', '.join(new[:3])}" if new else "removed a module"
        if threading.active_count() != self.threads:
            return "left a thread running"
        try:
            while True:
                pid, _ = os.waitpid(-1, os.WNOHANG)  # reap what a stage left; any still running: dirty
                if pid == 0:
                    return "left a child process running"
        except ChildProcessError:
            pass
        if signal.getitimer(signal.ITIMER_REAL) != (0.0, 0.0):
            return "left a timer set"
        fds = _fds()
        if fds is not None and self.fds is not None and fds - self.fds:
            return "left a file open"
        return None


class UnitState:
    """The process state ``worker.serve`` and a stage may change, captured before a unit."""

    def __init__(self) -> None:
        self.environ = _environ()
        self.cwd = os.getcwd()
        self.umask = os.umask(0o022)
        os.umask(self.umask)
        self.path = list(sys.path)
        self.fds = [os.dup(fd) for fd in (0, 1, 2)]
        self.streams = (sys.stdin, sys.stdout, sys.stderr)
        self.signals = {s: _getsignal(s) for s in _SIGNALS}
        root = logging.getLogger()
        self.logging = (list(root.handlers), root.level, logging.root.manager.disable)
        warnings = sys.modules.get("warnings")
        self.warnings = list(warnings.filters) if warnings else None
        self.recursion = sys.getrecursionlimit()
        socket = sys.modules.get("socket")
        self.timeout = socket.getdefaulttimeout() if socket else None

    def restore(self) -> None:
        for fd, saved in zip((0, 1, 2), self.fds, strict=True):
            os.dup2(saved, fd)
            os.close(saved)
        for new, old in zip((sys.stdin, sys.stdout, sys.stderr), self.streams, strict=True):
            if new is not old:
                try:
                    new.close()  # serve's own stream objects (fd 1 and 2 with closefd=False; /dev/null)
                except Exception:  # a stage's odd replacement: dropping it is enough
                    pass
        sys.stdin, sys.stdout, sys.stderr = self.streams
        for s, h in self.signals.items():
            if h is not None and _getsignal(s) is not h:
                signal.signal(s, h)
        root = logging.getLogger()
        handlers, level, disable = self.logging
        for h in root.handlers:
            if h not in handlers:
                h.close()
        root.handlers[:] = handlers
        root.setLevel(level)
        logging.disable(disable)
        warnings = sys.modules.get("warnings")
        if warnings is not None and self.warnings is not None:
            warnings.filters[:] = self.warnings
            warnings._filters_mutated()  # type: ignore[attr-defined]
        sys.setrecursionlimit(self.recursion)
        socket = sys.modules.get("socket")
        if socket is not None:
            socket.setdefaulttimeout(self.timeout)
        os.chdir(self.cwd)
        os.umask(self.umask)
        sys.path[:] = self.path
        if _environ() != self.environ:
            os.environ.clear()
            for k, v in self.environ.items():  # bytes from _data (or str): fsdecode gives str either way
                os.environ[os.fsdecode(k)] = os.fsdecode(v)


def write_all(fd: int, data: bytes) -> None:
    """Write all of ``data`` to the pipe ``fd`` (a pipe takes at most its buffer per call)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def serve_forever(job_fd: int, result_fd: int, once: bool) -> None:
    """The worker's loop (in the forked child): a job per line until EOF; never returns."""
    from palmcast.engine import worker

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # idle: Ctrl-C is the runner's (serve takes it while building)
    jobs = os.fdopen(job_fd, "rb", buffering=1 << 16)
    base = Baseline()
    code = 0
    try:
        while True:
            line = jobs.readline()
            if not line:
                break
            job = json.loads(line)
            state = UnitState()
            stage_module = ".".join(os.path.splitext(job["entry_file"])[0].split("/"))  # as run_stage names it
            shadowed = sys.modules.get(stage_module)
            try:
                code, res = worker.build(job)
            finally:
                state.restore()
                if shadowed is None:
                    sys.modules.pop(stage_module, None)  # executed afresh by the next unit
                else:
                    sys.modules[stage_module] = shadowed
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            retire = ("one unit per worker" if once else "the unit failed" if code else None) or base.dirty()
            write_all(result_fd, (json.dumps({"rc": code, "retire": retire, "result": res}) + "\n").encode())
            if retire:
                break
    finally:
        os._exit(code)
