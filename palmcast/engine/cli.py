"""``palmcast``: the command line (argument parsing plus one library call per command).

Exit codes are decided here only: 0 success, 1 a stage failed / verification
failed, 2 invalid pipeline.yaml or arguments, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from palmcast.engine.errors import EngineError, SpecError, UsageError

if TYPE_CHECKING:
    from palmcast.engine.project import Project
    from palmcast.engine.spec import Plan


class _Formatter(argparse.HelpFormatter):
    # argparse sizes help to the terminal with shutil.get_terminal_size, which imports shutil
    # (and zlib, bz2, lzma) on every command, --help or not; os.get_terminal_size is enough.
    width: int | None = None

    def __init__(self, prog: str, **kw: Any) -> None:
        if _Formatter.width is None:
            import os

            try:
                _Formatter.width = int(os.environ.get("COLUMNS") or os.get_terminal_size().columns) - 2
            except (OSError, ValueError):
                _Formatter.width = 78
        super().__init__(prog, width=kw.pop("width", None) or _Formatter.width, **kw)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a: Any, **kw: Any) -> None:
        kw.setdefault("formatter_class", _Formatter)
        super().__init__(*a, **kw)

    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own convention)
        # entry() prefixes "palmcast: "; name only the subcommand here, so the prefix is not doubled
        sub = self.prog.split(" ", 1)[1] if " " in self.prog else ""
        raise UsageError(f"{sub + ': ' if sub else ''}{message} (see {self.prog} --help)")


class _Skipped:
    """Stands in for the subparser of a command not being run (see ``build_parser``)."""

    def add_argument(self, *a: Any, **kw: Any) -> None:
        pass


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command line; with ``only``, just that command's subparser (the same options and
    messages: each subparser costs argparse and gettext about a millisecond to build)."""
    p = _Parser(prog="palmcast", description="Cached, reproducible pipeline runner (see docs/engine.md).")
    p.add_argument("-C", dest="root", default=".", help="start here instead of the current directory (pipeline.yaml is looked for here and in the directories above)")
    subparsers = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    class sub:  # noqa: N801 - stands in for `subparsers`
        @staticmethod
        def add_parser(name: str, **kw: Any) -> Any:
            return subparsers.add_parser(name, **kw) if only is None or name == only else _Skipped()

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--profile", "-p", default=None, help="parameter profile (default: the file's default_profile)")
        sp.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", help="override one parameter (a YAML scalar, or a flow list like [256, 448])")

    def kernels(sp: argparse.ArgumentParser) -> None:  # the values of palmcast.engine.kernels.MODES (not imported here)
        sp.add_argument("--kernels", choices=("x86-64-v3", "native"), default="x86-64-v3",
                        help="SIMD kernels of numpy, OpenBLAS, torch, OpenCV and llvmpipe: capped at AVX2 + FMA so that "
                             "AVX-512 CPUs compute as AVX2 ones (default), or each library's own choice (docs/engine.md, Kernels)")

    r = sub.add_parser("run", help="build stale stages")
    r.add_argument("stages", nargs="*", help="stages to build (globs such as 'train[*]'); default: all")
    common(r)
    r.add_argument("--until", default=None, help="build everything up to and including this stage")
    r.add_argument("--force", action="append", default=[], metavar="STAGE", help="rebuild this stage even if up to date (globs)")
    r.add_argument("--dry-run", "-n", action="store_true", help="only say what would run and why")
    r.add_argument("-j", "--jobs", type=int, default=None, help="units (stages, shards) to run at once (default: 1; with --executor ray, as many as the cluster's resources allow)")
    r.add_argument("--keep-going", "-k", action="store_true", help="after a failure, keep building what does not depend on it")
    r.add_argument("--json", action="store_true", help="print the run record as JSON (a sweep: its comparison)")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    r.add_argument("--executor", choices=("local", "ray"), default="local", help="where units run: worker processes on this machine (default), or Ray tasks (pip install 'palmcast[ray]')")
    r.add_argument("--address", default=None, metavar="ADDR", help="with --executor ray: the Ray cluster to use (host:port, or 'auto'); default: a local Ray instance")
    r.add_argument("--retries", type=int, default=None, metavar="N", help="with --executor ray: retry a unit whose worker died up to N times (default 2)")
    r.add_argument("--name", default=None, help="a named run: publish under NAME, not the profile (default with --set: named after the overrides)")
    r.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2", help="run the grid of these values as named runs and compare them")
    r.add_argument("--pull", action="store_true", help="first fetch from the remote what the plan lacks (verified), then build the rest")
    r.add_argument("-r", "--remote", default=None, metavar="NAME", help="with --pull: this remote (default: the default remote)")
    kernels(r)

    rs = sub.add_parser("runs", help="run records, newest first, with their headline metrics")
    rs.add_argument("--profile", "-p", default=None, help="only runs of this profile")
    rs.add_argument("--name", default=None, metavar="GLOB", help="only runs whose name matches")
    rs.add_argument("-n", "--limit", type=int, default=20, help="at most N runs (0: all)")
    rs.add_argument("--json", action="store_true", help="the run records as JSON")

    df = sub.add_parser("diff", help="parameters, metrics and success rates that differ between two runs")
    df.add_argument("a", help="run id (or prefix), run name, profile, or KEY=VALUE[,KEY=VALUE] against the profile")
    df.add_argument("b", help="the other side, in the same forms")
    df.add_argument("--profile", "-p", default=None, help="the profile KEY=VALUE sides are set against")
    df.add_argument("--all", action="store_true", help="also what is equal")
    df.add_argument("--json", action="store_true", help="the comparison as JSON")

    s = sub.add_parser("status", help="which stages are up to date or stale, and why")
    s.add_argument("stages", nargs="*", help="stages to report (globs such as 'train[*]'); default: all")
    common(s)
    s.add_argument("--explain", action="store_true", help="the whole chain of causes")
    s.add_argument("--json", action="store_true", help="print each stage's state and causes as JSON")
    s.add_argument("--remote", nargs="?", const="", default=None, metavar="NAME",
                   help="also say which stale stages the remote (default: the default remote) can supply (asks the remote)")

    def transfer(sp: argparse.ArgumentParser, verb: str) -> None:
        sp.add_argument("stages", nargs="*", help=f"stages to {verb} with their upstream (globs); default: the whole plan")
        common(sp)
        sp.add_argument("--until", default=None, help="everything up to and including this stage")
        sp.add_argument("-r", "--remote", default=None, metavar="NAME", help="the remote (default: the default remote)")
        sp.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2", help="every point of this grid (as run --sweep)")

    ps = sub.add_parser("push", help="upload the plan's built artifacts to a remote (objects first, each manifest last)")
    transfer(ps, "push")
    pl = sub.add_parser("pull", help="fetch what the plan lacks from a remote, each file verified against its manifest")
    transfer(pl, "pull")
    pl.add_argument("--all", action="store_true", help="also the shards of stages fetched whole (default: only what a run needs)")

    rm = sub.add_parser("remote", help="the remotes of this clone: add, list, remove")
    acts = rm.add_subparsers(dest="action", required=True, parser_class=_Parser) if only in (None, "remote") else None
    if acts is not None:
        ra = acts.add_parser("add", help="add a remote: a directory, or s3://bucket/prefix")
        ra.add_argument("name")
        ra.add_argument("url", help="a directory (/path, file:///path) or s3://bucket[/prefix] (any fsspec URL)")
        ra.add_argument("--default", action="store_true", help="make it the default remote (the first one added is)")
        ra.add_argument("--endpoint-url", default=None, metavar="URL", help="an S3-compatible server that is not AWS, e.g. http://127.0.0.1:9000")
        acts.add_parser("list", help="list the remotes (* marks the default)")
        rr = acts.add_parser("remove", help="forget a remote (deletes nothing on it)")
        rr.add_argument("name")

    d = sub.add_parser("dag", help="print the stage graph, each stage marked up to date or stale")
    common(d)
    d.add_argument("--mermaid", action="store_true", help="Mermaid flowchart (classes 'fresh' and 'stale' colour the nodes)")

    sh = sub.add_parser("show", help="key, path, params and metrics of a stage")
    sh.add_argument("stage", help="a stage instance or a glob, e.g. 'train[goal]' or 'train[*]'")
    common(sh)
    sh.add_argument("--path", action="store_true", help="print only where the current output lives")
    sh.add_argument("--json", action="store_true", help="print key, path, params and metrics as JSON")

    v = sub.add_parser("verify", help="re-hash every artifact; optionally recompute a stage")
    v.add_argument("--recompute", action="append", default=[], metavar="STAGE", help="rebuild this stage outside the store and compare its outputs byte for byte (repeatable, globs)")
    common(v)
    v.add_argument("--json", action="store_true", help="print corrupt artifacts and recompute differences as JSON")
    kernels(v)

    g = sub.add_parser("gc", help="remove artifacts no recent run uses")
    g.add_argument("--keep-last", type=int, default=1, metavar="N", help="keep what the last N runs of each profile used")
    g.add_argument("--profile", "-p", dest="profiles", action="append", default=None, metavar="PROFILE",
                   help="keep only what this profile uses (repeatable); default: what every profile uses")
    g.add_argument("--dry-run", "-n", action="store_true", help="only say what would be removed")
    g.add_argument("--forget", action="append", default=[], metavar="NAME", help="drop these named runs (globs) first; their artifacts go unless a profile or another run needs them")
    g.add_argument("--remote", default=None, metavar="NAME", help="collect this remote instead of the local store: remove what no run record of this project names")
    return p


def _project(args: argparse.Namespace) -> Project:
    from palmcast.engine.project import Project, find_root

    return Project.open(find_root(Path(args.root)))


def cmd_run(args: argparse.Namespace) -> int:
    from palmcast.engine.cli_run import cmd_run as run  # the run command's code, loaded only for it

    return run(args)


def cmd_runs(args: argparse.Namespace) -> int:
    import fnmatch

    from palmcast.engine.runs import load_records, resolved_names, runs_table

    project = _project(args)
    if args.profile is not None:
        project.check_profile(args.profile)
    every = load_records(project.root)
    recs = [r for r in every if (args.profile is None or r.get("profile") == args.profile)
            and (args.name is None or fnmatch.fnmatchcase(r.get("name") or "", args.name))]
    recs = recs[: args.limit] if args.limit > 0 else recs
    if args.json:
        print(json.dumps(recs, indent=1, sort_keys=True))
    elif recs:
        print(runs_table(recs))
        for line in resolved_names(every, recs):
            print(line)
    elif every:
        which = " and ".join(w for w in (f"--profile {args.profile}" if args.profile else "",
                                          f"--name {args.name}" if args.name else "") if w)
        print(f"no run matches {which} ({len(every)} runs recorded; `palmcast runs` lists them)")
    else:
        print("no runs recorded (runs/ is empty)")
    return 0


def cmd_diff(args: argparse.Namespace) -> int:
    from palmcast.engine.diff import check_comparable, compare, markdown, sides

    project = _project(args)
    if args.profile is not None:
        project.check_profile(args.profile)
    a, b = sides(project, args.a, args.b, args.profile)
    check_comparable(a, b)  # a side never built is one line and exit 1, not a table of dashes
    d = compare(a, b, args.all)
    project.save_caches()
    for line in d.get("notes", []):
        print(f"palmcast: diff: {line}", file=sys.stderr)
    print(json.dumps(d, indent=1, sort_keys=True) if args.json else markdown(d))
    return 0


def _command_line(args: argparse.Namespace, command: str, stage: str) -> str:
    """``palmcast run 'train[goal]' --profile tiny --set a=1``: the command that builds ``stage`` with
    the settings of this one (profile and overrides), to paste."""
    import shlex

    parts = ["palmcast", command, shlex.quote(stage)]
    if getattr(args, "profile", None):
        parts += ["--profile", shlex.quote(args.profile)]
    for s in getattr(args, "sets", None) or []:
        parts += ["--set", shlex.quote(s)]
    return " ".join(parts)


def _match(plan: Plan, pattern: str, option: str | None = None) -> list[str]:
    import fnmatch

    from palmcast.engine.spec import suggest

    esc = pattern.replace("[", "[[]")
    hits = [n for n, i in plan.instances.items() if n == pattern or i.template == pattern or fnmatch.fnmatchcase(n, esc)]
    if not hits:
        opt = f"{option} {pattern}: " if option else ""
        raise SpecError(f"{opt}unknown stage '{pattern}' in profile '{plan.profile}'" + suggest(pattern, set(plan.instances) | {i.template for i in plan.instances.values()}))
    return hits


def cmd_status(args: argparse.Namespace) -> int:
    from palmcast.engine.explain import chain, explain_all, summary
    from palmcast.engine.resolve import select

    project = _project(args)
    plan = project.plan(args.profile, args.sets)
    names = select(plan, args.stages)
    # a stage whose external input does not exist yet (the paper data before FrankMocap ran) waits for it
    keyed, waiting = project.keymaker.keys_or_waiting(plan, names)
    known = explain_all(plan, keyed, project.store)
    report = {n: known[n] if n in known else {"state": "waiting", "key": None, "causes": [waiting[n]]}
              for n in plan.instances if n in known or n in waiting}
    project.save_caches()
    supply = ""
    if args.remote is not None:  # only when asked: a plain status makes no remote call
        from palmcast.engine.cli_remote import mark_supplied

        supply = mark_supplied(project, args.remote or None, report, keyed)
    lines = []
    if args.json:
        lines.append(json.dumps({"profile": plan.profile, "stages": report}, indent=1))
    else:
        for n, r in report.items():
            if r["state"] == "up-to-date":
                lines.append(f"up to date  {n}")
            elif r["state"] == "waiting":
                lines.append(f"waiting     {n}  ({summary(r['causes'])})")
            else:
                can = f"; {supply}" if r.get("remote") else ""
                lines.append(f"stale       {n}  ({summary(r['causes'])}{can})")
                if args.explain:
                    lines.append("\n".join(chain(report, plan, n, depth=2)))
    out = "".join(line + "\n" for line in lines)
    sys.stdout.write(out)
    if args.remote is not None:
        return 0  # the remote's answer may change with nothing here changing: no stamp
    from palmcast.engine import evidence

    evidence.offer(project.root, out)  # the next identical status may be answered from a stamp (fastpath.py)
    return 0


def cmd_dag(args: argparse.Namespace) -> int:
    from palmcast.engine.dag import mermaid, states, text

    project = _project(args)
    plan = project.plan(args.profile, args.sets)
    try:
        marks = states(plan, project)
    except EngineError as e:  # e.g. an input file is missing: the graph is still worth printing
        marks = None
        print(f"palmcast: dag: stages not marked stale or up to date: {str(e).splitlines()[0]}", file=sys.stderr)
    print(mermaid(plan, marks) if args.mermaid else text(plan, marks))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    project = _project(args)
    plan = project.plan(args.profile, args.sets)
    names = _match(plan, args.stage)
    keyed = project.keymaker.keys(plan, names)
    project.save_caches()
    out: dict[str, Any] = {}
    for n in names:
        k = keyed[n]
        done = project.store.complete(k.key)
        info: dict[str, Any] = {"key": k.key, "path": project.rel(project.store.path(k.key)), "built": done, "params": k.instance.params}
        if done:
            m = project.store.manifest(k.key)
            info.update(metrics=m.get("metrics", {}), outputs={o: project.rel(project.store.path(k.key) / o) for o in k.instance.outputs}, built_at=m.get("ended"), duration_s=m.get("duration_s"))
        out[n] = info
    if args.path:
        missing = [n for n in names if not out[n]["built"]]
        if missing:
            raise EngineError(f"stage {missing[0]} has no current output (run `{_command_line(args, 'run', missing[0])}` first)")
        for n in names:
            print(project.store.path(out[n]["key"]))
        return 0
    if args.json:
        print(json.dumps(out, indent=1, sort_keys=True))
        return 0
    for n, i in out.items():
        print(f"{n}\n  key:     {i['key']}\n  path:    {i['path']}{'' if i['built'] else '  (not built)'}")
        print(f"  params:  {json.dumps(i['params'], sort_keys=True)}")
        if i["built"]:
            for o, p in i["outputs"].items():
                print(f"  output:  {o} -> {p}")
            for m, v in sorted(i["metrics"].items()):
                print(f"  metric:  {m} = {v}")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from palmcast.engine.verify import recompute, verify_store

    if args.recompute:
        from palmcast.engine.kernels import apply

        apply(args.kernels)  # rebuild with the kernels the stored build had (by default)
    project = _project(args)
    if args.profile is not None:
        project.check_profile(args.profile)
    bad = verify_store(project.store)
    results: dict[str, Any] = {"corrupt": bad, "recompute": {}}
    for line in bad:
        print(f"CORRUPT  {line}", file=sys.stderr)
    code = 1 if bad else 0
    if args.recompute:
        plan = project.plan(args.profile, args.sets)
        for pat in args.recompute:
            for n in _match(plan, pat, "--recompute"):
                diffs = recompute(project, plan, n)
                results["recompute"][n] = diffs
                if diffs:
                    code = 1
                    print(f"NOT DETERMINISTIC  {n}: " + "; ".join(diffs), file=sys.stderr)
                else:
                    print(f"deterministic  {n}: recomputed outputs are byte-identical")
    if args.json:
        print(json.dumps(results, indent=1))
    elif not bad:
        print(f"ok: {len(project.store.keys())} artifacts verified")
    return code


def cmd_gc(args: argparse.Namespace) -> int:
    if args.remote is not None:
        from palmcast.engine.cli_remote import gc_remote

        return gc_remote(args)
    from palmcast.engine.gc import collect

    if args.keep_last < 1:
        raise UsageError(f"gc: --keep-last must be >= 1, got {args.keep_last}")
    project = _project(args)
    for prof in args.profiles or []:
        project.check_profile(prof)
    if args.forget:
        from palmcast.engine.gc import forgotten

        for pat in args.forget:
            if not forgotten(project, [pat]):
                named = sorted(n for n in project.store.latest_profiles() if n not in project.spec.profiles)
                raise UsageError(f"gc: --forget {pat}: no named run matches" + (f" (named runs: {', '.join(named[:8])}"
                                 + (", ..." if len(named) > 8 else "") + ")" if named else " (there are no named runs)"))
    removed, kept, scratch = collect(project, args.keep_last, args.dry_run, profiles=args.profiles, forget=args.forget)
    verb = "would remove" if args.dry_run else "removed"
    for k in removed:
        print(f"{verb} {k}")
    for k in scratch:
        print(f"{verb} scratch {k}")
    print(f"{verb} {len(removed)} artifacts and {len(scratch)} orphaned scratch directories, kept {kept}")
    return 0


def _remote_cmd(name: str) -> Any:
    def cmd(args: argparse.Namespace) -> int:
        from palmcast.engine import cli_remote  # loaded only by the remote commands

        return getattr(cli_remote, name)(args)
    return cmd


COMMANDS = {"run": cmd_run, "status": cmd_status, "dag": cmd_dag, "show": cmd_show, "verify": cmd_verify, "gc": cmd_gc,
            "runs": cmd_runs, "diff": cmd_diff, "push": _remote_cmd("cmd_push"), "pull": _remote_cmd("cmd_pull"),
            "remote": _remote_cmd("cmd_remote")}


def _command(argv: list[str]) -> str | None:
    """The command word of ``argv`` if it is one (so only its subparser is built), else None
    (an option first, ``--help``, a typo: the whole parser)."""
    from palmcast.engine.fastpath import split_argv

    word = split_argv(argv)[0]
    return word if word in COMMANDS else None


def entry(argv: list[str] | None = None) -> int:
    """Run one command and return its exit code (``main`` without ``sys.exit``)."""
    try:
        args = build_parser(_command(sys.argv[1:] if argv is None else argv)).parse_args(argv)
        return COMMANDS[args.command](args)
    except EngineError as e:
        for line in str(e).splitlines() or [type(e).__name__]:
            print(f"palmcast: {line}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("palmcast: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `palmcast dag | head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # disk full, permissions, a name too long: one line naming the file
        where = f"{e.filename}: " if e.filename else ""
        print(f"palmcast: {where}{e.strerror or e}", file=sys.stderr)
        return 1
    except SystemExit as e:  # --help
        return int(e.code or 0)
    finally:
        sys.stdout.flush()


def main() -> None:
    """Entry point of the ``palmcast`` console script."""
    sys.exit(entry())


if __name__ == "__main__":
    main()
