"""The runner: decide what to build, hand it to the execute loop, record the run.

Units are stages, shards and merges. ``prepare`` decides which instances are
reused and which units must run; ``schedule.execute`` runs them (one runner's,
or every point of a sweep at once) in worker processes of an executor
(``local_executor.LocalExecutor`` by default): a unit starts when every unit it
reads from has been built or reused, up to ``jobs`` at once. A failure skips
its dependants; without ``keep_going`` no new unit starts after it (running
ones finish), as with make. Ctrl-C (or SIGTERM) stops the workers, which
remove their temporary builds. ``summarise`` publishes and every run writes
``runs/<id>.json``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from palmcast.engine.clock import utc_iso_ms, utc_stamp_us
from palmcast.engine.keys import Keyed, shard_key
from palmcast.engine.runs import record_facts

if TYPE_CHECKING:
    from palmcast.engine.executor import Executor
    from palmcast.engine.project import Project
    from palmcast.engine.spec import Plan

# ENGINE_PARENT and LocalExecutor come from the module __getattr__ below, on first use
__all__ = ["ENGINE_PARENT", "LocalExecutor", "RunOptions", "Runner", "Unit", "plan_keys", "run_id", "write_record"]  # noqa: F822


def __getattr__(name: str) -> Any:
    # imported on first use: a no-op run needs neither the execute loop nor the local executor's module
    if name == "ENGINE_PARENT":
        from palmcast.engine.schedule import ENGINE_PARENT

        return ENGINE_PARENT
    if name == "LocalExecutor":
        from palmcast.engine.local_executor import LocalExecutor

        return LocalExecutor
    raise AttributeError(name)


# Plain classes, not dataclasses: `dataclasses` imports inspect, ast and dis (about 30 ms of
# every no-op run, which builds no unit).
class Unit:
    __slots__ = ("id", "instance", "kind", "key", "deps", "shard", "force", "status", "error", "bad_input",
                 "duration", "log")

    def __init__(self, id: str, instance: str, kind: str, key: str, deps: list[str],
                 shard: tuple[int, int] | None = None, force: bool = False) -> None:
        self.id, self.instance, self.key, self.deps = id, instance, key, deps
        self.kind = kind  # "stage" | "shard" | "merge"
        self.shard, self.force = shard, force
        self.status = "pending"  # pending running built reused failed skipped interrupted
        self.error = ""
        self.bad_input = False  # the stage refused its input in one line: no traceback tail
        self.duration = 0.0
        self.log = ""

    def __repr__(self) -> str:
        return f"Unit({self.id!r}, {self.status})"


class RunOptions:
    def __init__(self, jobs: int = 1, keep_going: bool = False, force: list[str] | None = None,
                 dry_run: bool = False) -> None:
        self.jobs, self.keep_going, self.dry_run = jobs, keep_going, dry_run
        self.force = force if force is not None else []


_last_id = [""]


def run_id() -> str:
    """A new run id: UTC time to the microsecond and the pid (never the same twice in a process,
    so the points of a sweep, created one after another, each get their own)."""
    while True:
        rid = utc_stamp_us() + f"-{os.getpid()}"
        if rid != _last_id[0]:
            _last_id[0] = rid
            return rid


class Runner:
    def __init__(self, project: Project, plan: Plan, keyed: dict[str, Keyed], options: RunOptions, reporter: Any,
                 executor: Executor | None = None) -> None:
        from palmcast.engine.local_executor import LocalExecutor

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
        from palmcast.engine.explain import explain_all, summary
        from palmcast.engine.lease import take_lease

        store = self.p.store
        self.lease = take_lease(self, store, plan_keys(self.keyed))  # gc keeps these until the run ends
        store.prefetch_checks([k.key for k in self.keyed.values()])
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
        """Why a complete artifact may not be reused (``Store.damage``: every file vouched for),
        and for an output that is published, every file's digest through the stat cache (it is
        about to be copied). The store's own files are hashed without the stat cache: the
        checked cache vouches for them, and 10,000 store files would triple the stat cache's JSON."""
        from palmcast.engine.integrity import published_damage

        d = self.p.store.damage(k.key)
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
                "run": self.id,
                "commit": self.p.commit(),
                "python": sys.version.split()[0],
            },
        }

    # ------------------------------------------------------------ execution

    def execute(self) -> str:
        """Run every unit; returns the run status: ok | failed | interrupted (``schedule.execute``)."""
        if not self.units:
            return "ok"  # nothing to build: the execute loop (signal, selectors) is not even imported
        from palmcast.engine.schedule import execute

        return execute([self], self.executor, self.opt.keep_going, self.rep)[0]

    @staticmethod
    def _tail(log: str, n: int = 12) -> str:
        from palmcast.engine.schedule import tail

        return tail(log, n)

    # ------------------------------------------------------------ after

    def _publish(self, name: str, action: dict[str, Any]) -> bool:
        """Copy the stage's published outputs into the work tree after checking every file's
        digest against the manifest; False (and the stage marked failed) on a mismatch."""
        k = self.keyed[name]
        if not k.instance.publish:
            return True
        from palmcast.engine.integrity import published_damage
        from palmcast.engine.publish import link_problem, publish_output

        for out, dest in k.instance.publish.items():
            target = self.p.root / dest
            problem = published_damage(self.p.store, k.key, out, self.p.keymaker.stat) or link_problem(self.p.root, dest)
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
            "ended": utc_iso_ms(),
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

    write_atomic(p, record_text(record))
    return p


def record_text(record: dict[str, Any]) -> str:
    """A run record as its file holds it."""
    return json.dumps(record, indent=1, sort_keys=True)
