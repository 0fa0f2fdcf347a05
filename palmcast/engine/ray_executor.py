"""Units as Ray tasks: ``palmcast run --executor ray [--address ADDR]``.

Each unit the runner would start locally becomes one Ray task that reserves
the stage's ``resources:`` (so Ray places GPU stages on GPU nodes and runs no
more at once than the nodes hold). The task builds the unit with the same
``worker.serve`` as a local worker, inside the Ray worker process: the same
key lock (flock), temporary directory, manifest and atomic rename, so the
store and the run record do not depend on the executor. The project
directory (store, logs, stage code) must be at the same path on every node.

A task whose worker process dies (killed, out of memory, node lost) is
retried by Ray up to ``retries`` times; the retry's builder removes the
dead attempt's temporary build under the key lock, as after a local crash.
Ctrl-C cancels every task in flight: running ones get a KeyboardInterrupt
and clean up like a local worker; any still running after a few seconds are
killed, and the runner removes what they left.

Ray is imported only here, and only when this executor is asked for.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import tempfile
from typing import Any

from palmcast.engine.errors import ExecutorError
from palmcast.engine.executor import Done
from palmcast.engine.resources import Resources, unplaceable

# What a task gets from the driver's environment: palmcast's own variables and the paths
# it needs. Everything else (CUDA_VISIBLE_DEVICES above all) is the node's and Ray's.
FORWARDED = ("PYTHONPATH", "MUJOCO_GL")
# Tasks exchange only a job description and a result line, so a local instance needs
# little shared memory for objects (Ray's default takes 30% of the machine's memory).
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2
CANCEL_GRACE_S = 3.0
KILL_WAIT_S = 10.0
CONNECT_TIMEOUT_S = 5.0
LOCAL_START_ATTEMPTS = 2


def build_unit(job: dict[str, Any], env: dict[str, str]) -> tuple[int, bytes]:
    """Run on a Ray worker: build one unit with ``worker.serve``; (exit code, its output).

    ``serve`` points fds 1 and 2 at the unit's log, changes directory, installs signal
    handlers and logging; a Ray worker process serves many tasks, so all of it is put back.
    """
    from palmcast.engine import worker
    from palmcast.engine.kernels import apply

    saved_env = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    # the kernel cap for this node's CPU, before the stage loads numpy or torch; kept afterwards, as those
    # libraries are by then loaded under it (a Ray worker serves one driver's tasks)
    apply(env.get("PALMCAST_KERNELS", "native"))
    saved_fds = [os.dup(fd) for fd in (0, 1, 2)]
    saved_streams = (sys.stdin, sys.stdout, sys.stderr)
    saved_signals = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    root = logging.getLogger()
    saved_logging = (list(root.handlers), root.level)
    saved_cwd, saved_path = os.getcwd(), list(sys.path)
    try:
        with tempfile.TemporaryFile() as result:
            try:
                rc = worker.serve(job, result.fileno())
            finally:
                for fd, saved in zip((0, 1, 2), saved_fds, strict=True):
                    os.dup2(saved, fd)
                    os.close(saved)
                sys.stdin, sys.stdout, sys.stderr = saved_streams
            result.seek(0)
            return rc, result.read()
    finally:
        for s, h in saved_signals.items():
            signal.signal(s, h)
        root.handlers[:] = saved_logging[0]
        root.setLevel(saved_logging[1])
        os.chdir(saved_cwd)
        sys.path[:] = saved_path
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ExecutorError("--executor ray needs Ray, which is not installed: pip install 'palmcast[ray]' "
                            "(the version pinned in requirements.lock)") from None
    return ray


def _messages_to_stderr(ray: Any) -> tuple[Any, Any] | None:
    """Send the messages Ray's driver prints (a worker died, a task is retried) to stderr, one line each.

    Ray prints them to stdout, where they would break ``--json``; their first line is the news.
    Returns (module, original printer) to put back, or None if this Ray has no such printer.
    """
    mod = getattr(getattr(ray, "_private", None), "worker", None)
    original = getattr(mod, "print_to_stdstream", None)
    if original is None:
        return None

    def to_stderr(data: dict[str, Any], ignore_prefix: bool = False) -> None:
        for text in data.get("lines", []):
            first = next((ln.strip() for ln in str(text).splitlines() if ln.strip()), "")
            if first:
                print(f"ray: {first[:300]}", file=sys.stderr, flush=True)

    mod.print_to_stdstream = to_stderr
    return mod, original


def _one_line(e: BaseException) -> str:
    first = next((ln.strip() for ln in str(e).splitlines() if ln.strip()), "")
    return f"{type(e).__name__}: {first[:200]}" if first else type(e).__name__


class RayExecutor:
    """Units as Ray tasks on the cluster at ``address`` (None: a local instance sized to this machine)."""

    name = "ray"

    def __init__(self, address: str | None = None, jobs: int = 0, retries: int = 2, num_cpus: int | None = None) -> None:
        self.ray = _import_ray()
        self.address = address
        self.jobs = jobs  # 0: as many as the cluster's resources allow (Ray queues the rest)
        self.retries = retries
        self.num_cpus = num_cpus
        self.refs: dict[Any, str] = {}
        self.remote: Any = None
        self.owns_connection = False
        self._patched: tuple[Any, Any] | None = None

    # ------------------------------------------------------------ connection

    def where(self) -> str:
        return f"at {self.address}" if self.address else "on this machine"

    def connect(self) -> None:
        ray = self.ray
        if self.remote is not None:
            return
        if not ray.is_initialized():  # a caller (a benchmark) may have connected already
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
            if self.address:
                self._check_reachable(self.address)
            try:
                if self.address:
                    ray.init(address=self.address, **kw)
                else:
                    self._start_local(kw)
            except Exception as e:  # noqa: BLE001 - Ray raises bare Exception, e.g. "timed out during startup"
                if not self.address:
                    raise ExecutorError(f"--executor ray: cannot start a local Ray instance ({_one_line(e)})") from None
                raise ExecutorError(f"--address {self.address}: cannot connect to a Ray cluster ({_one_line(e)}); "
                                    "start one with `ray start --head`, or leave out --address for a local instance") from None
            self.owns_connection = True
        self.remote = ray.remote(build_unit)
        self._patched = _messages_to_stderr(ray)

    def _start_local(self, kw: dict[str, Any]) -> None:
        """A local instance; tried twice, as Ray gives its node a fixed 30 s to start (a loaded machine needs more)."""
        for attempt in range(LOCAL_START_ATTEMPTS):
            try:
                self.ray.init(address="local", num_cpus=self.num_cpus,  # None: Ray counts (cgroup-aware)
                              object_store_memory=LOCAL_OBJECT_STORE_BYTES, **kw)
                return
            except Exception as e:  # noqa: BLE001
                if attempt + 1 == LOCAL_START_ATTEMPTS or "timed out during startup" not in str(e):
                    raise
                self.ray.shutdown()  # stop what did start before trying again

    @staticmethod
    def _check_reachable(address: str) -> None:
        """Fail fast on a HOST:PORT nobody listens at (``ray.init`` would wait for minutes)."""
        import socket

        hostport = address.removeprefix("ray://")
        host, sep, port = hostport.rpartition(":")
        if not sep or not port.isdigit():
            if address != "auto":
                raise ExecutorError(f"--address {address}: expected HOST:PORT (the head node's `ray start --head` "
                                    "address), ray://HOST:PORT or auto")
            return
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as e:
            raise ExecutorError(f"--address {address}: nothing answers at {hostport} ({e.strerror or e}); "
                                "start the cluster with `ray start --head` there, or leave out --address "
                                "for a local instance") from None

    # ------------------------------------------------------------ Executor

    def check(self, needs: dict[str, Resources]) -> None:
        self.connect()
        nodes = [n["Resources"] for n in self.ray.nodes() if n.get("Alive")]
        problem = unplaceable(needs, nodes, self.where())
        if problem:
            raise ExecutorError(problem)

    def capacity(self) -> int:
        return self.jobs if self.jobs > 0 else sys.maxsize

    def in_flight(self) -> int:
        return len(self.refs)

    def submit(self, uid: str, job: dict[str, Any], env: dict[str, str], resources: Resources) -> None:
        self.connect()
        fwd = {k: v for k, v in env.items() if k in FORWARDED or k.startswith("PALMCAST_")}
        opts = dict(resources.ray_options(), max_retries=self.retries, retry_exceptions=False, name=uid)
        self.refs[self.remote.options(**opts).remote(job, fwd)] = uid

    def wait(self, timeout: float) -> list[Done]:
        ray = self.ray
        refs = list(self.refs)
        ready, _ = ray.wait(refs, num_returns=1, timeout=timeout)
        if ready:
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        return [self._outcome(ref, self.refs.pop(ref)) for ref in ready]

    def _outcome(self, ref: Any, uid: str) -> Done:
        ex = self.ray.exceptions
        try:
            rc, out = self.ray.get(ref)
            return Done(uid, rc, out)
        except ex.TaskCancelledError:
            return Done(uid, 130, b'{"status": "interrupted"}\n')
        except ex.RayTaskError as e:  # the task itself raised: palmcast not importable on the node, say
            return Done(uid, 1, b"", f"the Ray task could not build the unit ({_one_line(e.cause or e)})")
        except ex.RayError as e:  # the worker or its node died; Ray has used the retries
            return Done(uid, 1, b"", f"its Ray worker died ({_one_line(e)}) on each of {self.retries + 1} "
                                     f"attempt(s) (--retries {self.retries})")

    def cancel(self) -> list[str]:
        ray = self.ray
        refs = list(self.refs)
        for ref in refs:
            ray.cancel(ref)  # running tasks get a KeyboardInterrupt and clean up as a local worker does
        if refs:
            # The interrupt lands at the stage's next Python instruction, not inside a long
            # C call (a sleep, one big kernel), so the rest are killed after a grace period.
            _, left = ray.wait(refs, num_returns=len(refs), timeout=CANCEL_GRACE_S)
            for ref in left:
                ray.cancel(ref, force=True)
            # Return once they are gone: their key locks are free then, so the runner can
            # remove the temporary builds they left.
            if left:
                ray.wait(left, num_returns=len(left), timeout=KILL_WAIT_S)
        uids = list(self.refs.values())
        self.refs.clear()
        return uids

    def close(self) -> None:
        if self.owns_connection and self.ray.is_initialized():
            self.ray.shutdown()
        self.owns_connection = False
        self.remote = None
        if self._patched is not None:
            self._patched[0].print_to_stdstream = self._patched[1]
            self._patched = None
