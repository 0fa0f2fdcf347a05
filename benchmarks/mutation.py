"""Mutation check of the engine's safety code: does a small wrong change to it fail a test?

Not part of the default suite (it runs the engine tests once per mutant). For each module that
decides reuse, damage, publication, gc, locks or keys, it makes small mutants of the source
(one at a time: a comparison flipped, ``and``/``or`` swapped, a ``not`` dropped, a guard's ``if``
made false, a statement deleted, a constant changed), writes each into a copy of the project in
a temporary directory, runs the tests that guard that module against it (``pytest -x``, two
workers) and counts the mutant *killed* if a test fails (or the run hangs past ``--timeout``),
*survived* if every test passes. The original module is put back after each mutant, and its byte
code removed both times (a same-size mutant written within one second would otherwise be read
from a stale ``.pyc``).

    .venv/bin/python benchmarks/mutation.py --list                 # the mutants, nothing run
    .venv/bin/python benchmarks/mutation.py --modules gc,lease --max-mutants 10
    nice -n 10 .venv/bin/python benchmarks/mutation.py --json /tmp/mutation.json

Each module is run against the test files listed for it in ``GUARDS`` (``--all-tests``: the
whole of ``tests/engine``). The tests are first run unmutated; a failure there stops the script
(a mutant "killed" by an already failing test proves nothing). Survivors are printed with file,
line and the change; docs/benchmarks.md lists those of the recorded run with why each is
equivalent or what now covers it.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ENGINE = "palmcast/engine"

# module -> (functions to mutate, or None for all; the test files that guard it; a -k expression
# narrowing them to the tests that reach the module, or None). Narrowed by hand to keep a mutant
# to seconds on a shared 2-core machine; --all-tests runs every tests/engine file instead.
GUARDS: dict[str, tuple[list[str] | None, list[str], str | None]] = {
    "hashing": (["settled", "_valid_entry", "StatCache.digest", "StatCache._hit", "StatCache.tree", "StatCache.entries"],
                ["test_engine_hashing.py", "test_engine_hardening.py", "test_engine_treecache.py"],
                "hashing or treecache or in_place or damaged_caches"),
    "keys": (["shard_key", "KeyMaker.external", "KeyMaker.closure", "KeyMaker.deps", "KeyMaker.key"],
             ["test_engine_invalidation.py", "test_engine_spec_bounds.py"], None),
    "store": (["manifest_problem", "_file_list", "_valid_latest", "Store.complete", "Store.damage", "Store.lock",
               "Store.clean_tmp", "Store.sweep_tmp", "Store.publish", "Store.latest", "Store.update_latest"],
              ["test_engine_hardening.py", "test_engine_checked.py", "test_engine_scratch.py"], None),
    "integrity": (None, ["test_engine_hardening.py", "test_engine_checked.py"], None),
    "checked": (["_valid", "CheckedArtifacts.passes", "CheckedArtifacts.previous", "CheckedArtifacts.record"],
                ["test_engine_checked.py"], None),
    "publish": (None, ["test_engine_spec_bounds.py", "test_engine_hardening.py", "test_engine_commands.py"],
                "publish or flipped"),
    "runner": (["Runner.prepare", "Runner._damage", "Runner._publish", "plan_keys"],
               ["test_engine_hardening.py", "test_engine_spec_bounds.py"], None),
    "gc": (None, ["test_engine_hardening.py", "test_engine_commands.py", "test_engine_experiments.py",
                  "test_engine_scratch.py"], "gc or forget or scratch"),
    "lease": (None, ["test_engine_locks.py", "test_engine_hardening.py"], "lease or gc or lock"),
    "flock": (None, ["test_engine_locks.py"], None),
}

SWAP = {ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
        ast.In: ast.NotIn, ast.NotIn: ast.In, ast.Is: ast.IsNot, ast.IsNot: ast.Is}


@dataclass
class Mutant:
    module: str
    line: int
    op: str
    before: str
    after: str
    start: int  # byte offsets into the module's source
    end: int
    text: str  # the replacement

    def label(self) -> str:
        return f"{ENGINE}/{self.module}.py:{self.line} {self.op}: {self.before!r} -> {self.after!r}"


def _offsets(src: bytes) -> list[int]:
    out, pos = [0], 0
    for line in src.splitlines(keepends=True):
        pos += len(line)
        out.append(pos)
    return out


def _span(node: ast.AST, lines: list[int]) -> tuple[int, int]:
    return lines[node.lineno - 1] + node.col_offset, lines[node.end_lineno - 1] + node.end_col_offset


def _functions(tree: ast.Module, wanted: list[str] | None) -> list[ast.AST]:
    out = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            if wanted is None or node.name in wanted:
                out.append(node)
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef) and (
                        wanted is None or f"{node.name}.{sub.name}" in wanted):
                    out.append(sub)
    return out


def _skipped(fn: ast.AST) -> set[int]:
    """ids of nodes not to mutate: docstrings, f-string innards, annotations."""
    skip: set[int] = set()
    body = getattr(fn, "body", [])
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        skip.add(id(body[0]))
    for node in ast.walk(fn):
        if isinstance(node, ast.JoinedStr):
            skip.update(id(n) for n in ast.walk(node))
        for ann in (getattr(node, "annotation", None), getattr(node, "returns", None)):
            if ann is not None:
                skip.update(id(n) for n in ast.walk(ann))
    return skip


def mutants(module: str, wanted: list[str] | None) -> list[Mutant]:
    path = REPO / ENGINE / f"{module}.py"
    src = path.read_bytes()
    tree = ast.parse(src)
    lines = _offsets(src)
    original = ast.dump(tree)
    out: list[Mutant] = []
    seen: set[tuple[int, int, str]] = set()

    def add(node: ast.AST, op: str, new: ast.AST | str) -> None:
        start, end = _span(node, lines)
        text = new if isinstance(new, str) else ast.unparse(new)
        if (start, end, text) in seen:
            return
        mutated = src[:start] + text.encode() + src[end:]
        try:
            if ast.dump(ast.parse(mutated)) == original:
                return
        except SyntaxError:
            return
        seen.add((start, end, text))
        before = src[start:end].decode()
        out.append(Mutant(module, node.lineno, op, " ".join(before.split())[:90], text[:90], start, end, text))

    for fn in _functions(tree, wanted):
        skip = _skipped(fn)
        for node in ast.walk(fn):
            if id(node) in skip or node is fn:
                continue
            if isinstance(node, ast.Compare):
                for i, o in enumerate(node.ops):
                    if type(o) in SWAP:
                        new = ast.Compare(node.left, [*node.ops[:i], SWAP[type(o)](), *node.ops[i + 1:]], node.comparators)
                        add(node, "compare", new)
            elif isinstance(node, ast.BoolOp):
                add(node, "boolop", ast.BoolOp(ast.Or() if isinstance(node.op, ast.And) else ast.And(), node.values))
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
                add(node, "not-dropped", node.operand if not isinstance(node.operand, ast.BoolOp | ast.Compare)
                    else f"({ast.unparse(node.operand)})")
            elif isinstance(node, ast.If | ast.While) and not node.orelse and isinstance(node, ast.If):
                add(node.test, "guard-off", "False")
            elif isinstance(node, ast.Constant) and isinstance(node.value, bool):
                add(node, "constant", repr(not node.value))
            if isinstance(node, ast.AugAssign | ast.Raise) or (
                    isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)) or (
                    isinstance(node, ast.Assign) and all(isinstance(t, ast.Attribute | ast.Subscript) for t in node.targets)):
                add(node, "deleted", "pass")
            if isinstance(node, ast.Return) and node.value is not None and not (
                    isinstance(node.value, ast.Constant) and node.value.value is None):
                add(node, "return-none", "return None")
    out.sort(key=lambda m: (m.module, m.start, m.op, m.text))
    return out


def make_copy(dest: Path) -> None:
    """The working tree's engine, tests and pytest configuration (uncommitted edits included)."""
    for rel in ("palmcast", "tests"):
        shutil.copytree(REPO / rel, dest / rel, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(REPO / "pyproject.toml", dest / "pyproject.toml")


def _clear_pyc(copy: Path, module: str) -> None:
    for p in (copy / ENGINE / "__pycache__").glob(f"{module}.*.pyc"):
        p.unlink()


def run_tests(copy: Path, files: list[str], workers: int, timeout: float, extra: list[str],
              select: str | None = None) -> tuple[str, float, str]:
    """('pass' | 'fail' | 'timeout', seconds, last lines)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)
    env.pop("PALMCAST_TEST_KILL_AT", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--timeout", str(int(timeout)),
           "--basetemp", str(copy / ".pytest-tmp"),  # its own: never the shared /tmp/pytest-of-<user>
           *(["-n", str(workers)] if workers > 1 else []), *(["-k", select] if select else []), *extra,
           *[f"tests/engine/{f}" for f in files]]
    t = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout + 60,
                           start_new_session=True)
    except subprocess.TimeoutExpired as e:
        return "timeout", time.monotonic() - t, str(e.stdout or "")[-400:]
    tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-3:])
    return ("pass" if p.returncode == 0 else "fail"), time.monotonic() - t, tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", default=",".join(GUARDS), help="comma-separated engine modules (default: all of GUARDS)")
    ap.add_argument("--max-mutants", type=int, default=0, help="per module, a seeded sample of at most N (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--all-tests", action="store_true", help="run every tests/engine file against each mutant")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300, help="seconds per pytest run; a mutant past it counts as killed")
    ap.add_argument("--pytest", default="", help="extra pytest arguments, e.g. \"-m 'not slow'\"")
    ap.add_argument("--rerun", type=Path, help="only the survivors recorded in this --json file of an earlier run")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--json", type=Path, help="write every mutant's outcome here")
    args = ap.parse_args(argv)
    modules = [m for m in args.modules.split(",") if m]
    unknown = [m for m in modules if m not in GUARDS]
    if unknown:
        ap.error(f"unknown module(s) {unknown}; known: {', '.join(GUARDS)}")
    extra = args.pytest.split() if args.pytest else []
    all_files = sorted(p.name for p in (REPO / "tests/engine").glob("test_*.py"))
    plan: dict[str, list[Mutant]] = {}
    for m in modules:
        ms = mutants(m, GUARDS[m][0])
        if args.max_mutants and len(ms) > args.max_mutants:
            ms = sorted(random.Random(f"{args.seed}-{m}").sample(ms, args.max_mutants), key=lambda x: x.start)
        plan[m] = ms
    if args.rerun:
        old = {(r["module"], r["line"], r["op"], r["before"], r["after"])
               for r in json.loads(args.rerun.read_text()) if r["outcome"] == "SURVIVED"}
        plan = {m: [x for x in mutants(m, GUARDS[m][0]) if (m, x.line, x.op, x.before, x.after) in old] for m in modules}
        plan = {m: ms for m, ms in plan.items() if ms}
    if args.list:
        for ms in plan.values():
            for x in ms:
                print(x.label())
        print(f"{sum(len(v) for v in plan.values())} mutants in {len(plan)} modules")
        return 0
    results: list[dict] = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="palmcast-mutation-") as tmp:
        copy = Path(tmp)
        make_copy(copy)
        probe = subprocess.run([sys.executable, "-c", "import palmcast.engine.gc as g; print(g.__file__)"], cwd="/",
                               env={**os.environ, "PYTHONPATH": str(copy)}, capture_output=True, text=True)
        assert probe.stdout.strip().startswith(str(copy)), f"the copy is not what imports: {probe.stdout}{probe.stderr}"
        for m, ms in plan.items():
            files = all_files if args.all_tests else GUARDS[m][1]
            select = None if args.all_tests else GUARDS[m][2]
            target = copy / ENGINE / f"{m}.py"
            original = target.read_bytes()
            state, secs, tail = run_tests(copy, files, args.workers, args.timeout, extra, select)
            print(f"== {m}: {len(ms)} mutants against {', '.join(files)}" + (f" -k {select!r}" if select else "")
                  + f" (unmutated: {state}, {secs:.0f} s)", flush=True)
            if state != "pass":
                print(f"the tests fail unmutated; fix that first:\n{tail}", file=sys.stderr)
                return 2
            for i, x in enumerate(ms, 1):
                target.write_bytes(original[:x.start] + x.text.encode() + original[x.end:])
                _clear_pyc(copy, m)
                try:
                    state, secs, tail = run_tests(copy, files, args.workers, args.timeout, extra, select)
                finally:
                    target.write_bytes(original)
                    _clear_pyc(copy, m)
                outcome = {"pass": "SURVIVED", "fail": "killed", "timeout": "killed (timeout)"}[state]
                print(f"  [{i}/{len(ms)}] {outcome:16} {secs:5.0f} s  {x.label()}", flush=True)
                results.append({"module": m, "line": x.line, "op": x.op, "before": x.before, "after": x.after,
                                "outcome": outcome, "seconds": round(secs, 1), "tail": tail if state != "pass" else ""})
                if args.json:  # after every mutant: a run cut short keeps what it found
                    args.json.write_text(json.dumps(results, indent=1))
    print("\n| module | mutants | killed | survived | score |\n|---|---|---|---|---|")
    for m in plan:
        rs = [r for r in results if r["module"] == m]
        k = sum(r["outcome"] != "SURVIVED" for r in rs)
        print(f"| {m} | {len(rs)} | {k} | {len(rs) - k} | {100 * k / len(rs):.0f}% |" if rs else f"| {m} | 0 | | | |")
    k = sum(r["outcome"] != "SURVIVED" for r in results)
    if results:
        print(f"| all | {len(results)} | {k} | {len(results) - k} | {100 * k / len(results):.1f}% |")
    print(f"\nsurvivors ({len(results) - k}):")
    for r in results:
        if r["outcome"] == "SURVIVED":
            print(f"  {ENGINE}/{r['module']}.py:{r['line']} {r['op']}: {r['before']!r} -> {r['after']!r}")
    print(f"\n{time.monotonic() - t0:.0f} s in all")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
