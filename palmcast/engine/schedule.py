"""The execute loop: the units of one run, or of every point of a sweep, under one ``-j``.

Each ``Runner`` (one plan: a run, or one point of a sweep) has prepared its
units. Their units are merged by key: one key is one *task*, built once, by the
first runner that needs it (its *owner*: the job, the log and the manifest's run
id are the owner's); every other runner that needs the key records it as reused,
built by the owner in this sweep. So a sweep's shared upstream is built once and
its points' distinct units run side by side under the run's ``-j`` (tasks are
started in stage order, the points of one stage next to each other). Each key is
still built under its per-key lock by ``worker.serve``, as in a single run.

A task starts when every task it reads from has been built or reused. A failure
skips its dependants (in every runner that needs them). Without ``keep_going``
the runners that need the failed task start nothing new (running tasks finish,
as with make), while the other points of a sweep go on; with it, everything not
downstream of the failure is built. Ctrl-C stops every runner.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from palmcast.engine.executor import Executor
    from palmcast.engine.runner import Runner, Unit

ENGINE_PARENT = str(Path(__file__).resolve().parents[2])


class Task:
    """One key to build: the owner's unit, shown as ``id`` (the unit's id, plus ``@<run name>``
    where the runners' units of that id have different keys). A plain class: ``dataclasses``
    imports inspect, ast and dis, about 30 ms of every no-op run."""

    __slots__ = ("id", "unit", "owner", "runners", "deps")

    def __init__(self, id: str, unit: Unit, owner: int, runners: list[int], deps: list[str] | None = None) -> None:
        self.id = id
        self.unit = unit
        self.owner = owner  # index of the owning runner
        self.runners = runners  # every runner that needs the key, owner first
        self.deps = deps if deps is not None else []  # keys of the tasks it reads from

    # the reporter reads these off what it is given
    @property
    def key(self) -> str:
        return self.unit.key

    @property
    def status(self) -> str:
        return self.unit.status

    @status.setter
    def status(self, v: str) -> None:
        self.unit.status = v

    @property
    def error(self) -> str:
        return self.unit.error

    @error.setter
    def error(self, v: str) -> None:
        self.unit.error = v

    @property
    def duration(self) -> float:
        return self.unit.duration

    @property
    def log(self) -> str:
        return self.unit.log


def merge(runners: list[Runner]) -> dict[str, Task]:
    """The runners' units merged by key, in stage order (then runner order)."""
    keys_of_id: dict[str, set[str]] = {}
    for r in runners:
        for u in r.units.values():
            keys_of_id.setdefault(u.id, set()).add(u.key)
    tasks: dict[str, Task] = {}
    for i, r in enumerate(runners):
        for u in r.units.values():
            t = tasks.get(u.key)
            if t is None:
                shown = u.id if len(keys_of_id[u.id]) == 1 or len(runners) == 1 else f"{u.id} @{r.plan.label}"
                tasks[u.key] = Task(shown, u, i, [i], [r.units[d].key for d in u.deps])
            elif i not in t.runners:
                t.runners.append(i)
    order = {n: j for j, n in enumerate(runners[0].plan.instances)} if runners else {}
    within: dict[str, int] = {}  # a unit's place among its stage's units (shards, then the merge)
    for r in runners:
        seen: dict[str, int] = {}
        for u in r.units.values():
            within.setdefault(u.key, seen.get(u.instance, 0))
            seen[u.instance] = seen.get(u.instance, 0) + 1
    return dict(sorted(tasks.items(), key=lambda kv: (order.get(kv[1].unit.instance, len(order)), within[kv[0]], kv[1].owner)))


def worker_env(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(x for x in (os.fspath(root), ENGINE_PARENT, env.get("PYTHONPATH", "")) if x)
    env["PALMCAST_ROOT"] = os.fspath(root)
    return env


def execute(runners: list[Runner], executor: Executor, keep_going: bool, rep: Any) -> list[str]:
    """Run every runner's units as one graph; each runner's status: ok | failed | interrupted."""
    tasks = merge(runners)
    if not tasks:
        return ["ok"] * len(runners)
    by_id = {t.id: t for t in tasks.values()}
    ex = executor
    env = worker_env(runners[0].p.root)
    started: dict[str, float] = {}
    stopped: set[int] = set()  # runners that start nothing new after a failure (without keep_going)
    interrupted = False
    # Workers turn Ctrl-C into "interrupted" whatever they inherit; the runner must hear it
    # too, even when started with SIGINT ignored (a background job, some test harnesses)
    import threading

    main_thread = threading.current_thread() is threading.main_thread()  # signal.signal's rule
    previous = signal.signal(signal.SIGINT, signal.default_int_handler) if main_thread else None
    try:
        ex.check({t.unit.instance: runners[t.owner].keyed[t.unit.instance].instance.resources for t in tasks.values()})
        # An executor that can queue a job behind a busy worker (the local one at -j 1) gets the
        # next ready unit early, so the runner's work between units overlaps the worker's build.
        can_queue = getattr(ex, "can_queue", None)
        while True:
            _skip_failed_deps(tasks, rep)
            for t in tasks.values():
                full = ex.in_flight() >= ex.capacity()
                if full and not (can_queue is not None and can_queue()):
                    break
                if (t.status == "pending" and any(i not in stopped for i in t.runners)
                        and all(tasks[d].status in ("built", "reused") for d in t.deps)):
                    owner = runners[t.owner]
                    job, res = owner.job(t.unit), owner.keyed[t.unit.instance].instance.resources
                    if full:
                        if not ex.queue(t.id, job, env, res):  # type: ignore[attr-defined]
                            break
                        t.status = "running"  # it starts when the unit ahead of it ends
                        continue
                    ex.submit(t.id, job, env, res)
                    started[t.id] = time.monotonic()
                    t.status = "running"
                    rep.start(t, owner.actions[t.unit.instance]["reason"])
            if not ex.in_flight():
                break
            ended = ex.wait(0.5)
            behind = ex.take_started() if can_queue is not None else {}  # type: ignore[attr-defined]
            for d in ended:
                t = by_id[d.uid]
                t.unit.duration = time.monotonic() - started[d.uid]
                _finish(runners[t.owner], t, d.rc, d.out, d.lost, rep)
                nxt = behind.pop(d.uid, None)
                if nxt is not None:  # the queued unit started as this one ended
                    started[nxt] = time.monotonic()
                    q = by_id[nxt]
                    rep.start(q, runners[q.owner].actions[q.unit.instance]["reason"])
                if t.status == "interrupted":  # the worker got a signal the runner did not see
                    raise KeyboardInterrupt
                if t.status == "failed" and not keep_going:
                    stopped.update(t.runners)
            if can_queue is not None:
                for uid in ex.take_returned():  # type: ignore[attr-defined]
                    by_id[uid].status = "pending"  # its worker retired or died before taking it
    except KeyboardInterrupt:
        interrupted = True
        for uid in ex.cancel():
            by_id[uid].status = "interrupted"
            clean(runners[0].p.store, by_id[uid].key)
    finally:
        ex.close()
        if main_thread:
            signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
    for t in tasks.values():
        if t.status == "pending":
            t.status = "interrupted" if interrupted else "skipped"
            if not t.error:
                t.error = "interrupted" if interrupted else "not started (an earlier stage failed)"
    _share(runners, tasks)
    if interrupted:
        return ["interrupted"] * len(runners)
    return ["failed" if any(u.status in ("failed", "skipped") for u in r.units.values()) else "ok" for r in runners]


def _share(runners: list[Runner], tasks: dict[str, Task]) -> None:
    """Give every runner that did not own a task the task's outcome: reused if it was built."""
    for t in tasks.values():
        owner = runners[t.owner]
        for i in t.runners[1:]:
            r = runners[i]
            for u in r.units.values():
                if u.key != t.key:
                    continue
                if t.status in ("built", "reused"):
                    u.status, u.log, u.duration = "reused", "", 0.0
                    r.actions[u.instance]["reason"] = f"built for '{owner.plan.label}' in this sweep"
                else:
                    u.status, u.error, u.log, u.bad_input = t.status, t.error, t.unit.log, t.unit.bad_input


def clean(store: Any, key: str) -> None:
    """Remove what a dead worker left in ``.tmp`` for ``key`` (unless another run builds it)."""
    from palmcast.engine.flock import LockTimeout

    try:
        with store.lock(key).acquire(timeout=0):
            store.clean_tmp(key)
    except LockTimeout:
        pass


def _skip_failed_deps(tasks: dict[str, Task], rep: Any) -> None:
    changed = True
    while changed:
        changed = False
        for t in tasks.values():
            if t.status == "pending":
                bad = [d for d in t.deps if tasks[d].status in ("failed", "skipped")]
                if bad:
                    t.status = "skipped"
                    t.error = f"skipped: {tasks[bad[0]].unit.instance} failed"
                    rep.skipped(t)
                    changed = True


def _finish(owner: Runner, t: Task, rc: int, out: bytes, lost: str, rep: Any) -> None:
    u = t.unit
    res: dict[str, Any] = {}
    try:
        res = json.loads(out.decode().strip().splitlines()[-1]) if out.strip() else {}
    except (ValueError, IndexError):
        res = {}
    st = res.get("status")
    if st in ("built", "reused") and rc == 0:
        u.status = st
        if st == "reused":
            u.log = ""
    elif st == "interrupted":
        u.status = "interrupted"
        u.error = "interrupted"
    else:
        u.status = "failed"
        u.error = res.get("error") or lost or (f"worker died from signal {-rc}" if rc < 0 else f"worker exited with status {rc}")
        u.bad_input = bool(res.get("bad_input"))
        if not res:
            clean(owner.p.store, u.key)
    rep.finish(t, tail(u.log) if u.status == "failed" else "")


def tail(log: str, n: int = 12) -> str:
    """The last ``n`` lines of a log (empty if it cannot be read)."""
    try:
        with open(log, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 8192))
            lines = f.read().decode(errors="replace").splitlines()
        return "\n".join(lines[-n:])
    except OSError:
        return ""
