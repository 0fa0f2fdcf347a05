"""The local executor: each unit in a worker process on this machine, up to ``-j`` at once.

A worker is a forked child of the runner (about 1 ms), or ``python -m
palmcast.engine.worker`` with ``PALMCAST_EXECUTOR=subprocess``; either way a
crashing stage cannot take the runner down, and its result comes back as one
JSON line on a pipe (``executor.Done``).
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

from palmcast.engine.executor import Done
from palmcast.engine.resources import Resources


class Proc:
    """A running worker: a forked child (default) or a ``python -m palmcast.engine.worker`` process.

    Fork is the fast path (about 1 ms instead of about 80 ms of interpreter
    start and imports); ``PALMCAST_EXECUTOR=subprocess`` selects the other.
    Either way the stage runs in its own process, so its crash cannot take
    the runner down, and its result comes back as one JSON line on a pipe.
    """

    def __init__(self, pid: int, fd: int, popen: Any = None) -> None:
        self.pid, self.fd, self.popen, self.rc = pid, fd, popen, None

    def poll(self) -> bool:
        """Whether the process has exited (reaps it)."""
        if self.rc is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.rc = os.waitstatus_to_exitcode(status)
                if self.popen is not None:
                    self.popen.returncode = self.rc
        return self.rc is not None

    def drain(self, buf: bytearray) -> bool:
        """Read what the pipe holds into ``buf``; True at end of file."""
        while True:
            try:
                chunk = os.read(self.fd, 65536)
            except BlockingIOError:
                return False
            if not chunk:
                return True
            buf.extend(chunk)

    def wait(self) -> int:
        if self.rc is None:
            if self.popen is not None:
                self.rc = self.popen.wait()
            else:
                _, status = os.waitpid(self.pid, 0)
                self.rc = os.waitstatus_to_exitcode(status)
        self.close()
        return self.rc

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def wait_until(self, deadline: float) -> bool:
        while time.monotonic() < deadline:
            if self.poll():
                self.close()
                return True
            time.sleep(0.02)
        return False

    def terminate(self) -> None:
        os.kill(self.pid, 15)

    def kill(self) -> None:
        try:
            os.kill(self.pid, 9)
        except ProcessLookupError:
            pass


def spawn(job: dict[str, Any], env: dict[str, str]) -> Proc:
    """Start a worker for ``job``."""
    if os.environ.get("PALMCAST_EXECUTOR", "fork") == "subprocess" or not hasattr(os, "fork"):
        import subprocess

        p = subprocess.Popen([sys.executable, "-m", "palmcast.engine.worker"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, cwd=job["root"], env=env)
        assert p.stdin is not None and p.stdout is not None
        p.stdin.write(json.dumps(job).encode())
        p.stdin.close()
        fd = os.dup(p.stdout.fileno())
        p.stdout.close()
        os.set_blocking(fd, False)
        return Proc(p.pid, fd, p)
    from palmcast.engine import worker

    worker.preload()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: build, report, and never return into the runner
        code = 1
        try:
            os.close(r)
            os.environ.update(env)
            code = worker.serve(job, w)
        finally:
            os._exit(code)
    os.close(w)
    os.set_blocking(r, False)
    return Proc(pid, r)


class LocalExecutor:
    """Units as worker processes on this machine (``spawn``), up to ``jobs`` at once."""

    name = "local"

    def __init__(self, jobs: int) -> None:
        import selectors

        self.jobs = max(1, jobs)
        self.sel: selectors.BaseSelector | None = None  # opened by the first submit
        self.running: dict[str, tuple[Proc, bytearray]] = {}

    def check(self, needs: dict[str, Resources]) -> None:
        pass  # -j decides how many units run at once; declared resources are for cluster executors

    def capacity(self) -> int:
        return self.jobs

    def in_flight(self) -> int:
        return len(self.running)

    def submit(self, uid: str, job: dict[str, Any], env: dict[str, str], resources: Resources) -> None:
        import selectors

        if self.sel is None:
            self.sel = selectors.DefaultSelector()
        proc = spawn(job, env)
        self.sel.register(proc.fd, selectors.EVENT_READ, uid)
        self.running[uid] = (proc, bytearray())

    def wait(self, timeout: float) -> list[Done]:
        assert self.sel is not None
        done: list[str] = []
        for sk, _ in self.sel.select(timeout=timeout):
            proc, buf = self.running[sk.data]
            if proc.drain(buf):
                done.append(sk.data)
        # A worker whose stage left a child holding the pipe open is done when it exits.
        for uid, (proc, buf) in self.running.items():
            if uid not in done and proc.poll():
                proc.drain(buf)
                done.append(uid)
        out = []
        for uid in done:
            proc, buf = self.running.pop(uid)
            self.sel.unregister(proc.fd)
            out.append(Done(uid, proc.wait(), bytes(buf)))
        return out

    def cancel(self) -> list[str]:
        # Ctrl-C reaches the workers too (same process group): give them a moment to
        # clean up on their own, then SIGTERM, then SIGKILL.
        soft = time.monotonic() + 2
        for proc, _ in self.running.values():
            if not proc.wait_until(soft):
                try:
                    proc.terminate()
                except ProcessLookupError:
                    pass
        hard = time.monotonic() + 10
        for proc, _ in self.running.values():
            if proc.rc is None and not proc.wait_until(hard):
                proc.kill()
                proc.wait()
        uids = list(self.running)
        self.running.clear()
        return uids

    def close(self) -> None:
        if self.sel is not None:
            self.sel.close()
            self.sel = None
