"""The local executor: units in worker processes on this machine, up to ``-j`` at once.

A worker is forked from the runner and serves unit after unit while it stays clean
(``pool.py``: a fork per unit cost most of a unit's 5 ms budget), or is ``python -m
palmcast.engine.worker``, one per unit, with ``PALMCAST_EXECUTOR=subprocess``. Either
way a crashing stage cannot take the runner down, and its result comes back as one
JSON line on a pipe (``executor.Done``). At ``-j 1`` the next ready job can be queued
behind the busy worker (``LocalExecutor.queue``), so the runner's work between units
overlaps the build.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

from palmcast.engine.executor import Done
from palmcast.engine.resources import Resources

QUEUE_MAX_BYTES = 16384  # what an empty pipe holds everywhere (64 KiB on Linux, 16 KiB on macOS)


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


class PoolProc(Proc):
    """A forked pool worker (``pool.serve_forever``): jobs go down ``job_fd``, answers come up ``fd``."""

    def __init__(self, pid: int, fd: int, job_fd: int, env: dict[str, str]) -> None:
        super().__init__(pid, fd)
        self.job_fd, self.env = job_fd, env

    def send(self, job: dict[str, Any] | bytes) -> bool:
        """Hand the worker a job (or its encoded line); False if it is gone (its job pipe is broken)."""
        from palmcast.engine.pool import write_all  # imported by fork_worker already

        try:
            write_all(self.job_fd, job if isinstance(job, bytes) else (json.dumps(job) + "\n").encode())
        except BrokenPipeError:
            return False
        return True

    def answer(self, buf: bytearray) -> dict[str, Any] | None:
        """The worker's answer to its current job once its whole line has arrived (None before).
        Only the first line: the answer to a queued job may follow it in the same read."""
        end = buf.find(b"\n")
        if end < 0:
            return None
        try:
            ans = json.loads(bytes(buf[:end]))
        except ValueError:
            return None
        return ans if isinstance(ans, dict) and "result" in ans else None

    def close_job(self) -> None:
        if self.job_fd >= 0:
            os.close(self.job_fd)  # EOF: the worker exits once idle
            self.job_fd = -1

    def close(self) -> None:
        self.close_job()
        super().close()


def subprocess_mode() -> bool:
    return os.environ.get("PALMCAST_EXECUTOR", "fork") == "subprocess" or not hasattr(os, "fork")


def fork_worker(env: dict[str, str], inherited: list[int]) -> PoolProc:
    """Fork a pool worker; ``inherited``: the runner's descriptors the child must not keep
    (other workers' pipes: a worker holding another's job pipe would keep it from seeing EOF)."""
    from palmcast.engine import pool, worker

    worker.preload()
    job_r, job_w = os.pipe()
    res_r, res_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: serve jobs, and never return into the runner
        try:
            os.close(job_w)
            os.close(res_r)
            for fd in inherited:
                try:
                    os.close(fd)
                except OSError:
                    pass
            os.environ.update(env)
            pool.serve_forever(job_r, res_w, once=not pool.reuse_enabled())
        finally:
            os._exit(1)
    os.close(job_r)
    os.close(res_w)
    os.set_blocking(res_r, False)
    return PoolProc(pid, res_r, job_w, env)


def spawn(job: dict[str, Any], env: dict[str, str]) -> Proc:
    """Start a one-unit worker for ``job``: ``python -m palmcast.engine.worker``, or a fork on request."""
    if subprocess_mode():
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
    """Units as worker processes on this machine (pool workers, or ``spawn``), up to ``jobs`` at once."""

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)
        self.sel: Any = None  # a selectors.DefaultSelector, opened by the first submit
        self.running: dict[str, tuple[Proc, bytearray]] = {}
        self.idle: list[PoolProc] = []  # pool workers waiting for a job
        self.queued: dict[str, str] = {}  # uid of a running unit -> uid of the job queued behind it
        self.started: list[tuple[str, str]] = []  # (unit that ended, the queued unit that then started)
        self.returned: list[str] = []  # queued units their worker never took (``take_returned``)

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
        proc = spawn(job, env) if subprocess_mode() else self._pooled(job, env)
        self.sel.register(proc.fd, selectors.EVENT_READ, uid)
        self.running[uid] = (proc, bytearray())

    def can_queue(self) -> bool:
        """Whether ``queue`` would take a job now: at ``-j 1``, with a reusable pool worker busy
        and nothing queued behind it. (With more workers a job queued behind a long unit could
        wait while another worker idles, so only one worker queues.)"""
        from palmcast.engine.pool import reuse_enabled  # loaded already: a pool worker is running

        return (self.jobs == 1 and len(self.running) == 1 and not self.queued
                and isinstance(next(iter(self.running.values()))[0], PoolProc) and reuse_enabled())

    def queue(self, uid: str, job: dict[str, Any], env: dict[str, str], resources: Resources) -> bool:
        """Write ``job`` to the busy worker's pipe, to start the moment its unit ends: the runner's
        bookkeeping between two units (the answer, the next job) then overlaps the worker's build
        instead of following it. ``take_started`` says when it starts; ``take_returned``, if the
        worker retired or died without taking it (the runner then submits it again). False: not queued."""
        if not self.can_queue():
            return False
        (cur, (proc, _)), = self.running.items()
        assert isinstance(proc, PoolProc)
        line = (json.dumps(job) + "\n").encode()
        # The worker reads it only after its unit: a line the pipe cannot hold at once would block
        # the runner until then, so such a job waits for its turn instead.
        if len(line) > QUEUE_MAX_BYTES or proc.env != env or not proc.send(line):
            return False
        self.queued[cur] = uid
        return True

    def take_started(self) -> dict[str, str]:
        """``{unit that ended: queued unit that started behind it}`` since the last call."""
        out, self.started = dict(self.started), []
        return out

    def take_returned(self) -> list[str]:
        out, self.returned = self.returned, []
        return out

    def _pooled(self, job: dict[str, Any], env: dict[str, str]) -> PoolProc:
        """An idle worker of this environment (else a new one), given ``job``."""
        while self.idle:
            proc = self.idle.pop()
            if proc.env == env and proc.send(job):
                return proc
            self._retire(proc)  # another environment, or it died while idle
        assert self.sel is not None
        fds = [self.sel.fileno()] if hasattr(self.sel, "fileno") else []
        for p, _ in self.running.values():
            fds += [p.fd, getattr(p, "job_fd", -1)]
        for p in self.idle:
            fds += [p.fd, p.job_fd]
        proc = fork_worker(env, [fd for fd in fds if fd >= 0])
        if not proc.send(job):  # it died at once: its result pipe says so
            proc.close_job()
        return proc

    @staticmethod
    def _retire(proc: PoolProc) -> None:
        proc.close()
        proc.wait()

    def wait(self, timeout: float) -> list[Done]:
        import selectors  # loaded already by submit

        assert self.sel is not None
        done: list[str] = []
        for sk, _ in self.sel.select(timeout=timeout):
            proc, buf = self.running[sk.data]
            if proc.drain(buf) or (isinstance(proc, PoolProc) and proc.answer(buf) is not None):
                done.append(sk.data)
        # A worker whose stage left a child holding the pipe open is done when it exits.
        for uid, (proc, buf) in self.running.items():
            if uid not in done and proc.poll():
                proc.drain(buf)
                done.append(uid)
        out: list[Done] = []
        while done:
            uid = done.pop(0)
            proc, buf = self.running.pop(uid)
            behind = self.queued.pop(uid, None)
            ans = proc.answer(buf) if isinstance(proc, PoolProc) else None
            if ans is None:  # a one-unit worker, or a pool worker that died building
                self.sel.unregister(proc.fd)
                out.append(Done(uid, proc.wait(), bytes(buf)))
                if behind is not None:
                    self.returned.append(behind)
                continue
            out.append(Done(uid, int(ans["rc"]), (json.dumps(ans["result"]) + "\n").encode()))
            if ans.get("retire") or proc.rc is not None:
                self.sel.unregister(proc.fd)
                self._retire(proc)  # it exits after this answer, without reading a queued job
                if behind is not None:
                    self.returned.append(behind)
            elif behind is not None:  # it has already started the queued job
                rest = bytearray(buf[buf.index(b"\n") + 1:])
                self.sel.modify(proc.fd, selectors.EVENT_READ, behind)
                self.running[behind] = (proc, rest)
                self.started.append((uid, behind))
                if proc.answer(rest) is not None:
                    done.append(behind)
            else:
                self.sel.unregister(proc.fd)
                self.idle.append(proc)
        return out

    def cancel(self) -> list[str]:
        # Ctrl-C reaches the workers too (same process group): give them a moment to
        # clean up on their own, then SIGTERM, then SIGKILL. Closing the job pipes first
        # makes a pool worker exit once its unit ends, however it ends. A worker with a job
        # queued behind its unit would start that job next (it is in the pipe already): it
        # gets the SIGTERM at once, which it takes as the Ctrl-C it may have missed while idle.
        for uid, (proc, _) in self.running.items():
            if isinstance(proc, PoolProc):
                proc.close_job()
                if uid in self.queued:
                    try:
                        proc.terminate()
                    except ProcessLookupError:
                        pass
        self._close_idle()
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
        uids = list(self.running) + [q for q in [*self.queued.values(), *self.returned] if q not in self.running]
        self.running.clear()
        self.queued.clear()
        self.returned.clear()
        return uids

    def _close_idle(self) -> None:
        idle, self.idle = self.idle, []
        for proc in idle:
            self._retire(proc)

    def close(self) -> None:
        self._close_idle()
        if self.sel is not None:
            self.sel.close()
            self.sel = None
