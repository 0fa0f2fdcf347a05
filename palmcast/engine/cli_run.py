"""``palmcast run``: one plan, or every point of a sweep, built, published and recorded.

Split from ``cli.py`` (which keeps the parser and the other commands), and imported only
by ``run``, so the other commands load none of it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING, Any

from palmcast.engine.cli import _match, _project
from palmcast.engine.errors import UsageError

if TYPE_CHECKING:
    from palmcast.engine.project import Project
    from palmcast.engine.spec import Plan


def cmd_run(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"run: -j must be >= 1, got {args.jobs}")
    if args.executor != "ray" and (args.address is not None or args.retries is not None):
        raise UsageError(f"run: {'--address' if args.address is not None else '--retries'} applies to --executor ray only")
    if args.retries is not None and args.retries < 0:
        raise UsageError(f"run: --retries must be >= 0, got {args.retries}")
    if args.remote is not None and not args.pull:
        raise UsageError("run: -r/--remote applies to --pull only")
    if args.pull and args.dry_run:
        raise UsageError("run: --pull does not combine with --dry-run "
                         "(`palmcast status --remote` says what the remote can supply)")
    pulled = None
    if args.pull:
        from palmcast.engine.cli_remote import run_pull

        # what the remote has (every point's, with --sweep), verified, enters the store; the run
        # builds the rest; ``pulled`` leases the plan's keys until this returns
        pulled = run_pull(args)
    try:
        return _run(args)
    finally:
        if pulled is not None:
            pulled.release()


def _run(args: argparse.Namespace) -> int:
    from palmcast.engine.kernels import apply

    apply(args.kernels)  # before any worker (or a local Ray instance) loads numpy or torch
    project = _project(args)
    project.executor = args.executor  # plans for building: a requested GPU the builder lacks stops them (issue 17)
    if args.sweep:
        return _sweep(args, project)
    plan = project.plan(args.profile, args.sets, args.name)
    _check_name(args, project, plan)
    if args.executor == "local":
        from palmcast.engine.devices import cpu_only_note

        note = cpu_only_note(project.spec, plan.profile, plan.params)
        if note:
            print(f"palmcast: {note}", file=sys.stderr)
    return _run_plan(args, project, plan)[1]


def _check_name(args: argparse.Namespace, project: Project, plan: Plan) -> None:
    """A named run may not publish over a name whose current run had other settings (runs.py)."""
    if plan.name and not args.dry_run:
        from palmcast.engine.runs import check_unclaimed

        check_unclaimed(project.root, plan.name, plan.profile, plan.overrides, args.name is not None)


def _sweep(args: argparse.Namespace, project: Project) -> int:
    """Every grid point as its own runner, all units in one execute loop (shared keys built once)."""
    from palmcast.engine.clock import utc_iso_ms
    from palmcast.engine.reporter import PlainReporter
    from palmcast.engine.schedule import execute, merge
    from palmcast.engine.sweep import comparison, parse_axes, plan_points, write_comparison

    prefix, plans = plan_points(project, args.profile, args.sets, args.sweep, args.name)  # all checked before any work
    for plan in plans:
        _check_name(args, project, plan)
    t0, started = time.monotonic(), utc_iso_ms()
    stream = sys.stderr if args.json else sys.stdout
    rep: Any = PlainReporter(stream, args.quiet)
    if (executor := _executor(args)) is None:
        from palmcast.engine.local_executor import LocalExecutor

        executor = LocalExecutor(args.jobs or 1)  # one executor for every point: one -j
    runners = [_runner(args, project, plan, rep, executor) for plan in plans]
    tasks = merge(runners)
    for r in runners:
        own = sum(1 for t in tasks.values() if runners[t.owner] is r)
        rep.line(f"== {r.plan.name}: {len(r.units)} units to run ({own} its own, {len(r.units) - own} shared with an "
                 f"earlier point), {sum(a['action'] == 'reused' for a in r.actions.values())} stages reused")
    if args.dry_run:
        for r in runners:
            for n, a in r.actions.items():
                (rep.reused if a["action"] == "reused" else rep.planned)(f"{n} @{r.plan.name}", a["reason"])
        project.save_caches()
        return 0
    if tasks and stream.isatty() and not args.quiet:
        from palmcast.engine.reporter import RichReporter

        rep = RichReporter(len(tasks))
        for r in runners:
            r.rep = rep
    try:
        statuses = execute(runners, executor, args.keep_going, rep)
    finally:
        rep.close()
    records, code = [], 0
    for r, status in zip(runners, statuses, strict=True):
        rep.line(f"== {r.plan.name}")
        rec, c = _conclude(args, project, r, status, started, t0, print_json=False)
        records.append(rec)
        code = max(code, c)
    if "interrupted" in statuses:
        print("palmcast: interrupted; temporary builds were removed", file=sys.stderr)
    cmp = comparison(prefix, parse_axes(args.sweep), plans, records)
    d = write_comparison(project.root, cmp)
    if args.json:
        print(json.dumps(cmp, indent=1, sort_keys=True))
    else:
        print(f"sweep: {len(plans)} points; comparison {project.rel(d / 'sweep.md')} and sweep.json")
    return code


def _executor(args: argparse.Namespace) -> Any:
    """The Ray executor with --executor ray (not for --dry-run), else None (the runner's local one)."""
    if args.executor != "ray" or args.dry_run:
        return None
    from palmcast.engine.ray_executor import RayExecutor

    return RayExecutor(args.address, args.jobs or 0, 2 if args.retries is None else args.retries)


def _runner(args: argparse.Namespace, project: Project, plan: Plan, rep: Any, executor: Any) -> Any:
    """A prepared runner for ``plan`` (what is reused, what must run and why)."""
    from palmcast.engine.resolve import select
    from palmcast.engine.runner import Runner, RunOptions

    jobs = args.jobs or (0 if args.executor == "ray" else 1)  # 0: no limit of our own
    names = select(plan, args.stages, args.until)
    forced: set[str] = set()
    for f in args.force:
        forced.update(_match(plan, f, "--force"))
    keyed = project.keymaker.keys(plan, names)
    runner = Runner(project, plan, keyed, RunOptions(jobs, args.keep_going, args.force, args.dry_run), rep, executor)
    runner.prepare(forced)
    return runner


def _run_plan(args: argparse.Namespace, project: Project, plan: Plan) -> tuple[dict[str, Any] | None, int]:
    """Build one plan; returns (its run record, or None after --dry-run; the exit code)."""
    from palmcast.engine.clock import utc_iso_ms
    from palmcast.engine.reporter import PlainReporter

    t0 = time.monotonic()
    started = utc_iso_ms()
    stream = sys.stderr if args.json else sys.stdout
    runner = _runner(args, project, plan, PlainReporter(stream, args.quiet), _executor(args))
    if args.dry_run:
        for n, a in runner.actions.items():
            (runner.rep.reused if a["action"] == "reused" else runner.rep.planned)(n, a["reason"])
        project.save_caches()
        if args.json:
            print(json.dumps({"profile": plan.profile, "name": plan.name, "stages": runner.actions}, indent=1))
        return None, 0
    rep: Any = runner.rep
    _say_reused(rep, runner.actions)
    if runner.units and stream.isatty() and not args.quiet:
        from palmcast.engine.reporter import RichReporter

        rep = runner.rep = RichReporter(len(runner.units))
    try:
        status = runner.execute()
    finally:
        rep.close()
    record, code = _conclude(args, project, runner, status, started, t0)
    _offer_noop(args, project, runner, record)
    return record, code


def _say_reused(rep: Any, actions: dict[str, dict[str, Any]]) -> None:
    for n, a in actions.items():
        if a["action"] == "reused":
            rep.reused(n, a["reason"])


def _ok_line(record: dict[str, Any], plan: Plan, record_path: str, duration: str) -> str:
    built = sum(1 for a in record["stages"].values() if a["action"] == "built")
    reused = sum(1 for a in record["stages"].values() if a["action"] == "reused")
    named = f"; published as '{plan.name}'" if plan.name else ""
    return f"ok: {built} built, {reused} reused in {duration} s (record {record_path}{named})"


def _offer_noop(args: argparse.Namespace, project: Project, runner: Any, record: dict[str, Any]) -> None:
    """A no-op run's answer, for the next identical command to replay (fastpath.py): its record and
    its lines as printed above, with stand-ins for the run's id, times and duration."""
    if (record["status"] != "ok" or runner.units or args.json or args.executor == "ray"
            or any(a["action"] != "reused" for a in record["stages"].values())):
        return  # only a local, plain run that reused everything is answered by a stamp
    import io

    from palmcast.engine import evidence, fastpath
    from palmcast.engine.reporter import PlainReporter
    from palmcast.engine.runner import record_text

    stand_in = {**record, "id": fastpath.RUN_ID, "started": fastpath.STARTED, "ended": fastpath.ENDED,
                "duration_s": fastpath.DURATION}
    out = io.StringIO()
    rep = PlainReporter(out, args.quiet)
    rep.clock = lambda: fastpath.HMS  # type: ignore[method-assign]
    _say_reused(rep, runner.actions)
    rep.table(stand_in)
    runs = project.root / "runs"
    rep.line(_ok_line(stand_in, runner.plan, project.rel(runs / f"{fastpath.RUN_ID}.json"), fastpath.DURATION_2F))
    evidence.offer(project.root, out.getvalue(), record_text(stand_in), str(runs))


def _conclude(args: argparse.Namespace, project: Project, runner: Any, status: str, started: str, t0: float,
              print_json: bool = True) -> tuple[dict[str, Any], int]:
    """Publish, write the run record, print its table and every failure; (the record, its exit code)."""
    from palmcast.engine.runner import write_record

    plan, rep = runner.plan, runner.rep
    record = runner.summarise(status, started, t0)
    path = write_record(project, record)
    project.save_caches()
    if args.json and print_json:
        print(json.dumps(record, indent=1, sort_keys=True))
    rep.table(record)
    if record["status"] == "ok":
        rep.line(_ok_line(record, plan, project.rel(path), f"{record['duration_s']:.2f}"))
    for n, a in record["stages"].items():
        if a["action"] == "failed":
            unit = next((u for u in runner.units.values() if u.instance == n and u.status == "failed"), None)
            tail = runner._tail(unit.log) if unit and not unit.bad_input else ""
            at = f" (in '{plan.name}')" if args.sweep else ""
            print(f"palmcast: stage {n}{at} failed: {a.get('error')}; log: {a.get('log')}", file=sys.stderr)
            if tail:
                print("  " + tail.replace("\n", "\n  "), file=sys.stderr)
    if status == "interrupted" and not args.sweep:
        print("palmcast: interrupted; temporary builds were removed", file=sys.stderr)
    return record, record["exit_code"]
