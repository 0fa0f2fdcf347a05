"""The runner: decide what to build, build it in worker processes, record the run.

Units are stages, shards and merges. A unit starts when every unit it reads
from has been built or reused; up to ``jobs`` run at once, each in its own
``python -m palmcast.engine.worker`` process (so a crashing stage cannot take
the runner down). A failure skips its dependants; without ``keep_going`` no
new unit starts after it (running ones finish), as with make. Ctrl-C (or
SIGTERM) stops the workers, which remove their temporary builds. Every run
writes ``runs/<id>.json``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from palmcast.engine.executor import Done, Executor
from palmcast.engine.explain import explain_all, summary
from palmcast.engine.keys import Keyed, shard_key
from palmcast.engine.platform_info import platform_info
from palmcast.engine.project import Project
from palmcast.engine.publish import publish_output
from palmcast.engine.resources import Resources
from palmcast.engine.runs import record_facts
from palmcast.engine.spec import Plan

ENGINE_PARENT = str(Path(__file__).resolve().parents[2])


@dataclass
class Unit:
    id: str
    instance: str
    kind: str  # "stage" | "shard" | "merge"
    key: str
    deps: list[str]
    shard: tuple[int, int] | None = None
    force: bool = False
    status: str = "pending"  # pending running built reused failed skipped interrupted
    error: str = ""
    bad_input: bool = False  # the stage refused its input in one line: no traceback tail
    duration: float = 0.0
    log: str = ""


@dataclass
class RunOptions:
    jobs: int = 1
    keep_going: bool = False
    force: list[str] = field(default_factory=list)
    dry_run: bool = False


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


def run_id() -> str:
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ") + f"-{os.getpid()}"


class Runner:
    def __init__(self, project: Project, plan: Plan, keyed: dict[str, Keyed], options: RunOptions, reporter: Any,
                 executor: Executor | None = None) -> None:
        self.p = project
        self.executor: Executor = executor or LocalExecutor(options.jobs)
        self.plan = plan
        self.keyed = keyed
        self.opt = options
        self.rep = reporter
        self.id = run_id()
        self.units: dict[str, Unit] = {}
        self.actions: dict[str, dict[str, Any]] = {}
        self.final: dict[str, str | None] = {}

    # ------------------------------------------------------------ planning

    def prepare(self, forced: set[str]) -> None:
        from palmcast.engine.lease import take_lease

        store = self.p.store
        self.lease = take_lease(self, store, plan_keys(self.keyed))  # gc keeps these until the run ends
        why = None
        for name, k in self.keyed.items():
            inst = k.instance
            force = name in forced
            damage = None if force or not store.complete(k.key) else self._damage(k)
            if store.complete(k.key) and not force and damage is None:
                self.actions[name] = {"action": "reused", "reason": "up to date", "key": k.key}
                self.final[name] = None
                continue
            if why is None and damage is None:
                why = explain_all(self.plan, self.keyed, store)
            reason = ("forced (--force)" if force else f"rebuilding a damaged artifact: {damage}" if damage
                      else summary(why[name]["causes"]))
            user_force, force = force, force or damage is not None  # a damaged one is replaced, not reused
            self.actions[name] = {"action": "run", "reason": reason, "key": k.key}
            deps = [u for u in (self.final[x] for x in inst.upstream) if u is not None]
            if inst.shards:
                n = inst.shards
                shard_ids = []
                for i in range(n):
                    sk = shard_key(k.key, i, n)
                    if store.complete(sk) and not user_force and store.damage(sk) is None:
                        continue
                    uid = f"{name}#shard-{i}-of-{n}"
                    self.units[uid] = Unit(uid, name, "shard", sk, list(deps), (i, n), user_force or store.complete(sk))
                    shard_ids.append(uid)
                uid = f"{name}#merge"
                self.units[uid] = Unit(uid, name, "merge", k.key, deps + shard_ids, None, force)
            else:
                uid = name
                self.units[uid] = Unit(uid, name, "stage", k.key, deps, None, force)
            self.final[name] = uid

    def _damage(self, k: Keyed) -> str | None:
        """Why a complete artifact may not be reused: the cheap check (sizes, mtimes), and
        for an output that is published, every file's digest (it is about to be copied)."""
        from palmcast.engine.integrity import published_damage

        d = self.p.store.damage(k.key, self.p.keymaker.stat.digest)
        for out in k.instance.publish:
            d = d or published_damage(self.p.store, k.key, out, self.p.keymaker.stat)
        return d

    def job(self, u: Unit) -> dict[str, Any]:
        k = self.keyed[u.instance]
        inst = k.instance
        store = self.p.store
        inputs: dict[str, str] = {}
        input_keys: dict[str, str | None] = {}  # what a stage would otherwise read off the store's layout
        input_params: dict[str, Any] = {}
        sources: dict[str, dict[str, Any]] = {}  # where each input's recorded digests are (integrity.py)
        for n, ref in inst.inputs.items():
            if ref.stage is not None:
                up = self.keyed[ref.stage]
                inputs[n] = os.fspath(store.path(up.key) / (ref.output or ""))
                input_keys[n], input_params[n] = up.key, up.instance.params
                sources[n] = {"key": up.key, "output": ref.output}
            else:
                inputs[n] = os.fspath(k.input_paths[n])
                input_keys[n], input_params[n] = None, None
                sources[n] = {"digest": k.components["inputs"][n]["digest"]}
        shard_outputs = []
        if u.kind == "merge":
            n = inst.shards or 0
            shard_outputs = [{o: os.fspath(store.path(shard_key(k.key, i, n)) / o) for o in inst.outputs} for i in range(n)]
            # the merge reads its shards: their manifests hold the digests a ctime-only change is checked against
            sources.update({f"shard {i} {o}": {"key": shard_key(k.key, i, n), "output": o}
                            for i in range(n) for o in inst.outputs})
        safe = u.id.replace("/", "_").replace("#", ".")
        u.log = os.fspath(self.p.root / "runs" / "logs" / self.id / f"{safe}.log")
        return {
            "root": os.fspath(self.p.root),
            "key": u.key,
            "unit": u.id,
            "instance": u.instance,
            "entry_file": inst.entry_file,
            "function": inst.merge_function if u.kind == "merge" else inst.function,
            "params": inst.params,
            "variant": inst.variant,
            "inputs": inputs,
            "input_keys": input_keys,
            "input_params": input_params,
            "input_sources": sources,
            "outputs": inst.outputs,
            "shard": list(u.shard) if u.shard else None,
            "shard_outputs": shard_outputs,
            "force": u.force,
            "log": u.log,
            "manifest": {
                "stage": u.instance,
                "unit": u.kind,
                "shard": list(u.shard) if u.shard else None,
                "stage_key": k.key,
                "components": k.components,
                "profile": self.plan.profile,
                "overrides": self.plan.overrides,
                "name": self.plan.name,
                "platform": platform_info(),
                "run": self.id,
                "commit": self.p.commit(),
                "python": sys.version.split()[0],
            },
        }

    # ------------------------------------------------------------ execution

    def execute(self) -> str:
        """Run every unit; returns the run status: ok | failed | interrupted."""
        if not self.units:
            return "ok"
        ex = self.executor
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(x for x in (os.fspath(self.p.root), ENGINE_PARENT, env.get("PYTHONPATH", "")) if x)
        env["PALMCAST_ROOT"] = os.fspath(self.p.root)
        started: dict[str, float] = {}
        stopping = False
        status = "ok"
        # Workers turn Ctrl-C into "interrupted" whatever they inherit; the runner must hear it
        # too, even when started with SIGINT ignored (a background job, some test harnesses)
        main_thread = threading.current_thread() is threading.main_thread()  # signal.signal's rule
        previous = signal.signal(signal.SIGINT, signal.default_int_handler) if main_thread else None
        try:
            ex.check({u.instance: self.keyed[u.instance].instance.resources for u in self.units.values()})
            while True:
                self._skip_failed_deps()
                if not stopping:
                    for u in self.units.values():
                        if ex.in_flight() >= ex.capacity():
                            break
                        if u.status == "pending" and all(self.units[d].status in ("built", "reused") for d in u.deps):
                            ex.submit(u.id, self.job(u), env, self.keyed[u.instance].instance.resources)
                            started[u.id] = time.monotonic()
                            u.status = "running"
                            self.rep.start(u, self.actions[u.instance]["reason"])
                if not ex.in_flight():
                    break
                for d in ex.wait(0.5):
                    u = self.units[d.uid]
                    u.duration = time.monotonic() - started[d.uid]
                    self._finish(u, d.rc, d.out, d.lost)
                    if u.status == "interrupted":  # the worker got a signal the runner did not see
                        raise KeyboardInterrupt
                    if u.status == "failed":
                        status = "failed"
                        if not self.opt.keep_going:
                            stopping = True
        except KeyboardInterrupt:
            status = "interrupted"
            for uid in ex.cancel():
                self.units[uid].status = "interrupted"
                self._clean(self.units[uid].key)
        finally:
            ex.close()
            if main_thread:
                signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        for u in self.units.values():
            if u.status == "pending":
                u.status = "skipped" if status != "interrupted" else "interrupted"
                if not u.error:
                    u.error = "not started (an earlier stage failed)" if status == "failed" else "interrupted"
        return status

    def _clean(self, key: str) -> None:
        """Remove what a dead worker left in ``.tmp`` for ``key`` (unless another run builds it)."""
        from filelock import Timeout

        try:
            with self.p.store.lock(key).acquire(timeout=0):
                self.p.store.clean_tmp(key)
        except Timeout:
            pass

    def _skip_failed_deps(self) -> None:
        changed = True
        while changed:
            changed = False
            for u in self.units.values():
                if u.status == "pending":
                    bad = [d for d in u.deps if self.units[d].status in ("failed", "skipped")]
                    if bad:
                        u.status = "skipped"
                        u.error = f"skipped: {self.units[bad[0]].instance} failed"
                        self.rep.skipped(u)
                        changed = True

    def _finish(self, u: Unit, rc: int, out: bytes, lost: str = "") -> None:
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
                self._clean(u.key)
        self.rep.finish(u, self._tail(u.log) if u.status == "failed" else "")

    @staticmethod
    def _tail(log: str, n: int = 12) -> str:
        try:
            with open(log, "rb") as f:
                f.seek(0, 2)
                size = f.tell()
                f.seek(max(0, size - 8192))
                lines = f.read().decode(errors="replace").splitlines()
            return "\n".join(lines[-n:])
        except OSError:
            return ""

    # ------------------------------------------------------------ after

    def _publish(self, name: str, action: dict[str, Any]) -> bool:
        """Copy the stage's published outputs into the work tree after checking every file's
        digest against the manifest; False (and the stage marked failed) on a mismatch."""
        from palmcast.engine.integrity import published_damage
        from palmcast.engine.paths import inside

        k = self.keyed[name]
        for out, dest in k.instance.publish.items():
            target = self.p.root / dest
            problem = published_damage(self.p.store, k.key, out, self.p.keymaker.stat)
            if problem is None and not inside(os.fspath(self.p.root), os.fspath(target.parent)):
                problem = f"{dest} resolves outside the project (a symlink?)"
            if problem:
                action.update(action="failed", error=f"not published to {dest}: {problem}; the next run rebuilds it")
                return False
            publish_output(self.p.store.path(k.key) / out, target, self.p.keymaker.stat)
        return True

    def summarise(self, status: str, started: str, t0: float) -> dict[str, Any]:
        store = self.p.store
        stages: dict[str, Any] = {}
        latest: dict[str, Any] = {}
        for name, k in self.keyed.items():
            a = dict(self.actions[name])
            units = [u for u in self.units.values() if u.instance == name]
            if units:
                final = self.units[self.final[name] or ""]
                a["action"] = final.status
                a["duration_s"] = round(sum(u.duration for u in units), 4)
                a["units"] = {u.id: {"status": u.status, "key": u.key, "log": self.p.rel(u.log) if u.log else None, "error": u.error or None, "duration_s": round(u.duration, 4)} for u in units}
                if final.status == "failed" or any(u.status == "failed" for u in units):
                    failed = next(u for u in units if u.status == "failed")
                    a["action"] = "failed"
                    a["error"] = failed.error
                    a["log"] = self.p.rel(failed.log)
                elif final.status in ("skipped", "interrupted"):
                    a["error"] = final.error
            stages[name] = a
            if store.complete(k.key):
                latest[name] = {"key": k.key, "components": k.components, "run": self.id}
        if latest:
            store.update_latest(self.plan.label, latest)  # a named run publishes under its name
        for name in latest:
            if not self._publish(name, stages[name]):
                status = "failed"
        release = getattr(self, "lease", None)
        if release is not None:
            release()
        return {
            "id": self.id,
            "profile": self.plan.profile,
            "overrides": self.plan.overrides,
            "started": started,
            "ended": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "duration_s": round(time.monotonic() - t0, 4),
            "status": status,
            "exit_code": {"ok": 0, "failed": 1, "interrupted": 130}[status],
            "commit": self.p.commit(),
            "host": os.uname().nodename,
            "jobs": self.opt.jobs,
            "executor": self.executor.name,
            "stages": stages,
            **record_facts(store, self.plan, self.keyed, stages),
        }


def plan_keys(keyed: dict[str, Keyed]) -> set[str]:
    """Every unit key of a plan: its stages and their shards."""
    out: set[str] = set()
    for k in keyed.values():
        out.add(k.key)
        out.update(shard_key(k.key, i, k.instance.shards) for i in range(k.instance.shards or 0))
    return out


def write_record(project: Project, record: dict[str, Any]) -> Path:
    d = project.root / "runs"
    d.mkdir(exist_ok=True)
    p = d / f"{record['id']}.json"
    from palmcast.engine.jsonio import write_atomic

    write_atomic(p, json.dumps(record, indent=1, sort_keys=True))
    return p
