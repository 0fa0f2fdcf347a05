"""``palmcast remote``, ``push``, ``pull``, ``status --remote``, ``gc --remote`` and ``run --pull``:
the command-line half of the remote cache (the library half is remote.py, remote_fs.py, remote_gc.py).

Imported only by those commands, so every other command loads none of it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from palmcast.engine.cli import _project
from palmcast.engine.errors import UsageError


def _say(line: str) -> None:
    print(line, file=sys.stderr)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def cmd_remote(args: argparse.Namespace) -> int:
    from palmcast.engine import remote_config as rc

    project = _project(args)
    if args.action == "add":
        spec = rc.add(project.cache_dir, args.name, args.url, args.default, args.endpoint_url, Path.cwd())
        is_default = rc.load(project.cache_dir)["default"] == spec.name
        print(f"added {spec.describe()}{' (default)' if is_default else ''}")
    elif args.action == "remove":
        rc.remove(project.cache_dir, args.name)
        print(f"removed remote '{args.name}' (nothing on it was deleted)")
    else:
        rows = rc.listing(project.cache_dir)
        for spec, default in rows:
            at = f"  --endpoint-url {spec.endpoint_url}" if spec.endpoint_url else ""
            print(f"{'*' if default else ' '} {spec.name}  {spec.url}{at}")
        if not rows:
            print("no remotes (palmcast remote add NAME URL)")
    return 0


def _labels(points: list[dict[str, Any]]) -> dict[str, str]:
    """Every unit key of the points' plans -> its name (the first point's, for a shared key)."""
    from palmcast.engine.remote import unit_labels

    labels: dict[str, str] = {}
    for keyed in points:
        for k, label in unit_labels(keyed).items():
            labels.setdefault(k, label)
    return labels


def cmd_push(args: argparse.Namespace) -> int:
    from palmcast.engine import remote_config as rc
    from palmcast.engine.remote import push
    from palmcast.engine.remote_fs import open_backend

    project = _project(args)
    spec = rc.get(project.cache_dir, args.remote)
    labels = _labels(_points(project, args))
    t0 = time.monotonic()
    s = push(project, open_backend(spec), labels, _say)
    project.save_caches()
    dt = time.monotonic() - t0
    print(f"pushed {s['entries']} artifacts ({s['objects']} new objects, {_mb(s['bytes'])}) to {spec.describe()} in "
          f"{dt:.2f} s; {s['already']} already there" + (f"; {s['not_built']} not built here" if s["not_built"] else ""))
    return 0


def _points(project: Any, args: argparse.Namespace) -> list[dict[str, Any]]:
    """The keyed plan of a push or pull, or with ``--sweep`` the keyed plan of every grid point."""
    from palmcast.engine.resolve import select

    if getattr(args, "sweep", None):
        from palmcast.engine.sweep import plan_points

        plans = plan_points(project, args.profile, args.sets, args.sweep, None)[1]
    else:
        plans = [project.plan(args.profile, args.sets)]
    return [project.keymaker.keys(plan, select(plan, args.stages, getattr(args, "until", None))) for plan in plans]


def pull_plan(project: Any, args: argparse.Namespace, everything: bool) -> dict[str, Any]:
    from palmcast.engine import remote_config as rc
    from palmcast.engine.remote import entry_keys, pull, wanted
    from palmcast.engine.remote_fs import open_backend

    spec = rc.get(project.cache_dir, args.remote)
    points = _points(project, args)
    labels = _labels(points)
    t0 = time.monotonic()
    be = open_backend(spec)
    # nothing to ask when every stage is here (a run needs no shard of a stage it has; --all does)
    missing = [k for k in (labels if everything else [k.key for keyed in points for k in keyed.values()])
               if not project.store.complete(k)]
    if not missing:
        return {"spec": spec, "pulled": [], "refused": {}, "files": 0, "bytes": 0, "absent": 0, "s": 0.0}
    be.check()
    on_remote = entry_keys(be.list("entries/"))
    keys = list(dict.fromkeys(k for keyed in points for k in wanted(project, keyed, on_remote, everything)))
    s = pull(project, be, keys, labels, _say)
    project.save_caches()
    absent = len({k.key for keyed in points for k in keyed.values() if not project.store.complete(k.key)})
    return {**s, "spec": spec, "absent": absent, "s": time.monotonic() - t0}


def cmd_pull(args: argparse.Namespace) -> int:
    project = _project(args)
    s = pull_plan(project, args, args.all)
    refused = f"; {len(s['refused'])} refused" if s["refused"] else ""
    left = f"; {s['absent']} stage(s) still to build (`palmcast run`)" if s["absent"] else ""
    print(f"pulled {len(s['pulled'])} artifacts ({s['files']} files, {_mb(s['bytes'])}) from {s['spec'].describe()} in "
          f"{s['s']:.2f} s{refused}{left}")
    return 0


def run_pull(args: argparse.Namespace) -> _RunPullLease:
    """``run --pull``: the pull, in a child process (an object store's client leaves an event-loop
    thread behind, and the runner forks its workers). A remote that cannot be reached is a
    warning: the run builds what it must. A usage error (no such remote) stops the run.

    Returns the holder of a lease on the plan's keys (every point's with ``--sweep``), taken
    before the pull: keep it until the run has taken its own, so that a ``gc`` between the pull
    and the run cannot remove what was pulled."""
    from palmcast.engine.lease import take_lease
    from palmcast.engine.runner import plan_keys

    project = _project(args)
    keys = set().union(*(plan_keys(keyed) for keyed in _points(project, args)))
    project.save_caches()  # the child keys the plan from what this one hashed
    holder = _RunPullLease()
    holder.release = take_lease(holder, project.store, keys)
    argv = [sys.executable, "-m", "palmcast.engine", "-C", args.root, "pull", *args.stages]
    if args.profile is not None:
        argv += ["--profile", args.profile]
    for s in args.sets:
        argv += ["--set", s]
    if args.until is not None:
        argv += ["--until", args.until]
    if args.remote is not None:
        argv += ["-r", args.remote]
    for s in args.sweep:
        argv += ["--sweep", s]
    stream = sys.stderr if args.json else sys.stdout
    p = subprocess.run(argv, capture_output=True, text=True)
    if p.stdout:
        stream.write(p.stdout)
    err = p.stderr.rstrip("\n")
    if p.returncode == 2:
        raise UsageError(err.removeprefix("palmcast: ") if err else "run --pull: the pull failed")
    if err:
        print(err, file=sys.stderr)
    if p.returncode != 0:
        print("palmcast: warning: run --pull: nothing more pulled; building what is missing locally", file=sys.stderr)
    return holder


class _RunPullLease:
    """Holds ``run --pull``'s lease (``release``: drop it; dropped too when this goes)."""

    release: Any = None


def mark_supplied(project: Any, name: str | None, report: dict[str, Any], keyed: dict[str, Any]) -> str:
    """``status --remote``: mark each stale stage whose artifact the remote holds (``"remote":
    NAME`` in its report; one listing of the remote's entries) and return the text to show."""
    from palmcast.engine import remote_config as rc
    from palmcast.engine.remote import entry_keys
    from palmcast.engine.remote_fs import open_backend

    spec = rc.get(project.cache_dir, name, "--remote")
    stale = {keyed[n].key: n for n, r in report.items() if r["state"] != "up-to-date" and n in keyed}
    if stale:
        be = open_backend(spec)
        be.check()
        for k in entry_keys(be.list("entries/")) & set(stale):
            report[stale[k]]["remote"] = spec.name
    return f"remote '{spec.name}' can supply it (`palmcast pull`)"


def gc_remote(args: argparse.Namespace) -> int:
    from palmcast.engine import remote_config as rc
    from palmcast.engine.remote_fs import open_backend
    from palmcast.engine.remote_gc import remote_collect

    project = _project(args)
    spec = rc.get(project.cache_dir, args.remote, "--remote")
    s = remote_collect(project, open_backend(spec), args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for k in s["entries"]:
        print(f"{verb} {k}")
    note = f" ({s['unreadable']} unreadable entries: no object removed)" if s["unreadable"] else ""
    print(f"{verb} {len(s['entries'])} entries and {s['objects']} objects ({_mb(s['bytes'])}) from {spec.describe()} "
          f"that no run record of this project names, kept {s['kept']}{note}; other projects sharing the remote "
          "lose those entries too")
    return 0
