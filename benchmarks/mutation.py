"""Mutation check of the engine's safety code: does a small wrong change to it fail a test?

Not part of the default suite. For each module that decides reuse, damage, publication, gc,
locks or keys, it makes small mutants of the source (one at a time: a comparison flipped,
``and``/``or`` swapped, a ``not`` dropped, a guard's ``if`` made false, a statement deleted, a
bool constant flipped, a ``return X`` made ``return None``), writes each into a copy of the
project in a temporary directory (its ``.pyc`` removed before and after: a same-size mutant
written within one second would otherwise be read from a stale one) and runs tests against it.

Which tests: first, one unmutated run of every guard file in ``GUARDS`` under coverage.py
(``-n 2``), each test's lines recorded under its node id in the pytest process and in every
process it starts (subprocess CLIs, the engine's forked workers): the coverage map, and the
baseline (every test must pass, or the script stops). Then each mutant runs only the tests of its
module's guard files that executed one of its lines (``pytest -x``, one process, two workers
past a minute of tests), earlier killers of the same module first, then the fastest. A mutant
is *killed* if a test fails (or the run passes ``--timeout``) and that test, run alone on the
unmutated tree, passes (else *unconfirmed*, counted as not killed); *survived* if every
selected test passes; *not executed* if no guard test executes its lines (a survivor by
definition). ``--no-map`` runs the guard files whole (``-k`` narrowed) instead.

    .venv/bin/python benchmarks/mutation.py --list                 # the mutants, nothing run
    nice -n 19 .venv/bin/python benchmarks/mutation.py --modules gc,lease --map-file /tmp/map.json
    nice -n 19 .venv/bin/python benchmarks/mutation.py --shuffle --seed 36 --jobs 2 --json out.json

``--shuffle --seed N`` runs the mutants in a seeded random order, so a run stopped early (the JSON
is written after each mutant) is a uniform random sample of all of them. ``--rerun FILE``: only
the mutants not killed in an earlier ``--json``. The coverage map needs ``coverage`` (7.10 or
later) in the interpreter; while it is built, a ``.pth`` file in its site-packages starts
coverage in the processes that carry the run's environment variable, and is removed after.
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures
import json
import os
import queue
import random
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# The modules mutated and the tests that guard them, in one table (the engine's files are moving
# into sub-packages: update the paths here). module path -> (functions to mutate, or None for
# all; the tests/engine files that guard it; a -k expression narrowing them, used only without
# the coverage map). With the map (the default), a mutant runs only the guard tests that
# executed one of its lines in an unmutated run.
GUARDS: dict[str, tuple[list[str] | None, list[str], str | None]] = {
    "palmcast/engine/hashing.py": (
        ["settled", "_valid_entry", "StatCache.digest", "StatCache._hit", "StatCache.tree", "StatCache.entries"],
        ["test_engine_hashing.py", "test_engine_hardening.py", "test_engine_treecache.py"],
        "hashing or treecache or in_place or damaged_caches"),
    "palmcast/engine/keys.py": (
        ["shard_key", "KeyMaker.external", "KeyMaker.closure", "KeyMaker.deps", "KeyMaker.key"],
        ["test_engine_invalidation.py", "test_engine_spec_bounds.py", "test_engine_hardening2.py",
         "test_engine_spec_errors.py"], None),
    "palmcast/engine/store.py": (
        ["manifest_problem", "_file_list", "_valid_latest", "Store.complete", "Store.damage", "Store.lock",
         "Store.clean_tmp", "Store.sweep_tmp", "Store.publish", "Store.latest", "Store.update_latest"],
        ["test_engine_hardening.py", "test_engine_hardening2.py", "test_engine_checked.py", "test_engine_scratch.py"],
        None),
    "palmcast/engine/integrity.py": (
        None, ["test_engine_hardening.py", "test_engine_hardening2.py", "test_engine_checked.py"], None),
    "palmcast/engine/checked.py": (
        ["_valid", "CheckedArtifacts.passes", "CheckedArtifacts.previous", "CheckedArtifacts.record"],
        ["test_engine_checked.py"], None),
    "palmcast/engine/publish.py": (
        None, ["test_engine_spec_bounds.py", "test_engine_hardening.py", "test_engine_hardening2.py",
               "test_engine_commands.py"], "publish or flipped"),
    "palmcast/engine/runner.py": (
        ["Runner.prepare", "Runner._damage", "Runner._publish", "plan_keys"],
        ["test_engine_hardening.py", "test_engine_hardening2.py", "test_engine_spec_bounds.py"], None),
    "palmcast/engine/gc.py": (
        None, ["test_engine_hardening.py", "test_engine_commands.py", "test_engine_experiments.py",
               "test_engine_scratch.py"], "gc or forget or scratch"),
    "palmcast/engine/lease.py": (None, ["test_engine_locks.py", "test_engine_hardening.py"], "lease or gc or lock"),
    "palmcast/engine/flock.py": (None, ["test_engine_locks.py"], None),
}


def _stem(path: str) -> str:
    return Path(path).stem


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
    end_line: int = 0
    stmt_line: int = 0  # the first line of the statement holding it: the line coverage records

    def label(self) -> str:
        return f"{self.module}:{self.line} {self.op}: {self.before!r} -> {self.after!r}"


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
    path = REPO / module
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
        out.append(Mutant(module, node.lineno, op, " ".join(before.split())[:90], text[:90], start, end, text,
                          node.end_lineno or node.lineno, owner.get(id(node), node.lineno)))

    owner: dict[int, int] = {}  # id(node) -> the first line of the innermost statement holding it

    def mark(n: ast.AST, cur: int) -> None:
        for ch in ast.iter_child_nodes(n):
            c = ch.lineno if isinstance(ch, ast.stmt) else cur
            owner[id(ch)] = c
            mark(ch, c)

    for fn in _functions(tree, wanted):
        skip = _skipped(fn)
        mark(fn, fn.lineno)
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
    """The working tree's code, tests, docs and pytest configuration (uncommitted edits included):
    some guard tests read the docs (test_engine_commands.py reads docs/engine.md's example)."""
    for rel in ("palmcast", "tests", "docs", "stages"):
        shutil.copytree(REPO / rel, dest / rel, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(REPO / "pyproject.toml", dest / "pyproject.toml")  # not pipeline.yaml: a test's project
    # below the copy would find it (test_engine_spec_errors.py::test_no_pipeline_file)


def _clear_pyc(copy: Path, module: str) -> None:
    for p in (copy / module).parent.joinpath("__pycache__").glob(f"{_stem(module)}.*.pyc"):
        p.unlink()


def _failed(out: str) -> list[str]:
    """The node ids pytest's -ra summary names as failed or errored."""
    ids = []
    for line in out.splitlines():
        for tag in ("FAILED ", "ERROR "):
            if line.startswith(tag):
                ids.append(line[len(tag):].split(" - ")[0].strip())
    return ids


def run_tests(copy: Path, targets: list[str], workers: int, timeout: float, extra: list[str],
              select: str | None = None, env_extra: dict[str, str] | None = None,
              total: float | None = None) -> tuple[str, float, str, list[str]]:
    """('pass' | 'fail' | 'timeout', seconds, last lines, the failed node ids)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)
    env.pop("PALMCAST_TEST_KILL_AT", None)
    env.update(env_extra or {})
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--timeout", str(int(timeout)),
           "--basetemp", f"{copy}-pytest",  # its own (never the shared /tmp/pytest-of-<user>), outside the copy
           *(["-n", str(workers)] if workers > 1 else []), *(["-k", select] if select else []), *extra, *targets]
    t = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=total or timeout + 60,
                           start_new_session=True)
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode(errors="replace") if isinstance(e.stdout, bytes) else str(e.stdout or "")
        return "timeout", time.monotonic() - t, out[-400:], []
    out = p.stdout + p.stderr
    tail = "\n".join(out.strip().splitlines()[-3:])
    return ("pass" if p.returncode == 0 else "fail"), time.monotonic() - t, tail, _failed(out)


# -- the coverage map: which guard test executes which line, from one unmutated run -----------------

def build_map(copy: Path, files: list[str], workers: int, timeout: float, extra: list[str]) -> dict:
    """Run ``files`` once, unmutated, under coverage.py with each test's node id as its context, in
    every process a test starts (a .pth line in this interpreter's site-packages, present only
    for the run, starts coverage wherever ``PALMCAST_MUTATION_RC`` is set; coverage's own
    ``patch = _exit, fork`` follows the engine's forked workers). It is also the baseline: every
    test must pass. Returns {"lines": {module: {line: [test, ...]}}, "seconds": {test: s}}."""
    import site

    import coverage

    work = copy / ".mutation-map"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    rc = work / "coveragerc"
    rc.write_text(f"[run]\ndata_file = {work}/cov\nparallel = True\ninclude = {copy}/palmcast/*\n"
                  "patch = _exit, fork\n")
    log = work / "tests.jsonl"
    pth = Path(site.getsitepackages()[0]) / "palmcast_mutation_cov.pth"
    pth.write_text("import os, sys; os.environ.get('PALMCAST_MUTATION_RC') and "
                   "(sys.path.insert(0, os.environ['PALMCAST_MUTATION_DIR']), __import__('palmcast_mutation_startup'))\n")
    try:
        state, secs, tail, failed = run_tests(
            copy, [f"tests/engine/{f}" for f in files], workers, timeout, ["-p", "palmcast_mutation_ctx", *extra],
            env_extra={"PALMCAST_MUTATION_RC": str(rc), "COVERAGE_PROCESS_START": str(rc),
                       "PALMCAST_MUTATION_DIR": str(REPO / "benchmarks/mutation_cov"),
                       "PALMCAST_MUTATION_LOG": str(log)}, total=4 * 3600)
    finally:
        pth.unlink()
    if state != "pass":
        raise SystemExit(f"the guard tests fail unmutated ({state}); fix that first: {failed}\n{tail}")
    cov = coverage.Coverage(config_file=str(rc))
    cov.combine(data_paths=[str(work)], keep=True)
    data = cov.get_data()
    lines: dict[str, dict[int, list[str]]] = {}
    for fname in data.measured_files():
        rel = os.path.relpath(fname, copy)
        if rel in GUARDS:
            lines[rel] = {n: sorted(c for c in cs if c) for n, cs in data.contexts_by_lineno(fname).items()}
    seconds = {}
    for line in log.read_text().splitlines():
        r = json.loads(line)
        seconds[r["test"]] = r["seconds"]
    print(f"coverage map: {len(seconds)} tests of {', '.join(files)} in {secs:.0f} s (all passed)", flush=True)
    return {"lines": lines, "seconds": seconds, "files": files, "map_seconds": round(secs)}


def selection(m: Mutant, cmap: dict, kills: dict[str, int], every_file: bool = False) -> list[str]:
    """The guard tests (``every_file``: any tests/engine file) that executed one of the mutant's
    lines, earlier killers of this module first, then the fastest."""
    guard = {f"tests/engine/{f}" for f in (cmap["files"] if every_file else GUARDS[m.module][1])}
    by_line = cmap["lines"].get(m.module, {})
    tests: set[str] = set()
    # coverage records a multi-line statement under its first line: a mutant on its second line
    # is run against the tests that executed the statement
    for n in {m.stmt_line or m.line, *range(m.line, max(m.line, m.end_line) + 1)}:
        tests.update(t for t in by_line.get(n, by_line.get(str(n), [])) if t.split("::")[0] in guard)
    return sorted(tests, key=lambda t: (-kills.get(t, 0), cmap["seconds"].get(t, 1e9), t))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", default="", help="comma-separated module paths or names (default: all of GUARDS)")
    ap.add_argument("--max-mutants", type=int, default=0, help="a seeded uniform sample of at most N of all (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shuffle", action="store_true",
                    help="run the mutants in a seeded random order: a run stopped early is a uniform sample")
    ap.add_argument("--no-map", action="store_true", help="run each mutant against all its guard files (-k narrowed)")
    ap.add_argument("--all-tests", action="store_true",
                    help="every tests/engine file guards every module (with the map: those that execute the line)")
    ap.add_argument("--map-only", action="store_true", help="build --map-file and exit")
    ap.add_argument("--map-file", type=Path, help="the coverage map: read it if it exists, else build and write it")
    ap.add_argument("--jobs", type=int, default=1, help="mutants run at once, each in its own copy")
    ap.add_argument("--workers", type=int, default=2, help="pytest-xdist workers for the map and for large selections")
    ap.add_argument("--timeout", type=float, default=300, help="seconds per pytest run; a mutant past it counts as killed")
    ap.add_argument("--pytest", default="", help="extra pytest arguments, e.g. \"-m 'not slow'\"")
    ap.add_argument("--rerun", type=Path, help="only the survivors recorded in this --json file of an earlier run")
    ap.add_argument("--list", action="store_true", help="print the mutants and exit")
    ap.add_argument("--json", type=Path, help="write every mutant's outcome here (after each one)")
    ap.add_argument("--summary", type=Path, help="print the table and survivors of an earlier --json and exit")
    args = ap.parse_args(argv)
    if args.summary:
        rec = json.loads(args.summary.read_text())
        print_summary(rec["results"], rec["generated"])
        return 0
    wanted = [m for m in args.modules.split(",") if m] or list(GUARDS)
    modules = [g for g in GUARDS if g in wanted or _stem(g) in wanted]
    if len(modules) != len(wanted):
        ap.error(f"unknown module(s) in {wanted}; known: {', '.join(GUARDS)}")
    extra = args.pytest.split() if args.pytest else []
    every = [x for m in modules for x in mutants(m, GUARDS[m][0])]
    generated = {m: sum(x.module == m for x in every) for m in modules}
    if args.max_mutants and len(every) > args.max_mutants:
        every = sorted(random.Random(args.seed).sample(every, args.max_mutants), key=lambda x: (x.module, x.start))
    if args.shuffle:
        random.Random(args.seed).shuffle(every)
    if args.rerun:
        data = json.loads(args.rerun.read_text())
        old = {(r["module"], r["line"], r["op"], r["before"], r["after"])
               for r in (data["results"] if isinstance(data, dict) else data) if not killed(r)}
        every = [x for x in every if (x.module, x.line, x.op, x.before, x.after) in old]
    if args.list:
        for x in every:
            print(x.label())
        print(f"{len(every)} mutants in {len({x.module for x in every})} modules")
        return 0
    results: list[dict] = []
    lock = threading.Lock()
    kills: dict[str, dict[str, int]] = {m: {} for m in modules}
    confirmed: dict[str, bool] = {}  # killing test -> passes alone on the unmutated tree
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="palmcast-mutation-") as tmp:
        copies: queue.Queue[Path] = queue.Queue()
        for j in range(max(1, args.jobs)):
            c = Path(tmp) / f"copy{j}"
            c.mkdir()
            make_copy(c)
            copies.put(c)
        c0 = copies.get()
        probe = subprocess.run([sys.executable, "-c", "import palmcast.engine.gc as g; print(g.__file__)"], cwd="/",
                               env={**os.environ, "PYTHONPATH": str(c0)}, capture_output=True, text=True)
        assert probe.stdout.strip().startswith(str(c0)), f"the copy is not what imports: {probe.stdout}{probe.stderr}"
        cmap = None
        if not args.no_map:
            if args.map_file and args.map_file.exists():
                cmap = json.loads(args.map_file.read_text())
                print(f"coverage map read from {args.map_file} ({len(cmap['seconds'])} tests)", flush=True)
            else:
                files = sorted({f for m in modules for f in GUARDS[m][1]})
                if args.all_tests:
                    files = sorted(p.name for p in (REPO / "tests/engine").glob("test_*.py"))
                cmap = build_map(c0, files, args.workers, args.timeout, extra)
                if args.map_file:
                    args.map_file.write_text(json.dumps(cmap))
                if args.map_only:
                    return 0
        else:
            for m in modules:
                files = sorted(p.name for p in (REPO / "tests/engine").glob("test_*.py")) if args.all_tests else GUARDS[m][1]
                state, secs, tail, _ = run_tests(c0, [f"tests/engine/{f}" for f in files], args.workers, args.timeout,
                                                 extra, None if args.all_tests else GUARDS[m][2])
                print(f"== {m}: unmutated {state} ({secs:.0f} s)", flush=True)
                if state != "pass":
                    print(f"the tests fail unmutated; fix that first:\n{tail}", file=sys.stderr)
                    return 2
        copies.put(c0)

        def one(x: Mutant) -> dict:
            if cmap is not None:
                tests = selection(x, cmap, kills[x.module], args.all_tests)
                select, workers = None, (args.workers if sum(cmap["seconds"].get(t, 5) for t in tests) > 60 else 1)
            else:
                files = sorted(p.name for p in (REPO / "tests/engine").glob("test_*.py")) if args.all_tests else GUARDS[x.module][1]
                tests, select, workers = [f"tests/engine/{f}" for f in files], (None if args.all_tests else GUARDS[x.module][2]), args.workers
            rec = {"module": x.module, "line": x.line, "op": x.op, "before": x.before, "after": x.after,
                   "tests": len(tests)}
            if not tests:
                return {**rec, "outcome": "not executed", "seconds": 0.0, "tail": "no guard test executes this line"}
            copy = copies.get()
            try:
                target = copy / x.module
                original = target.read_bytes()
                target.write_bytes(original[:x.start] + x.text.encode() + original[x.end:])
                _clear_pyc(copy, x.module)
                try:
                    state, secs, tail, failed = run_tests(copy, tests, workers, args.timeout, extra, select)
                finally:
                    target.write_bytes(original)
                    _clear_pyc(copy, x.module)
                outcome = {"pass": "SURVIVED", "fail": "killed", "timeout": "killed (timeout)"}[state]
                if state == "fail" and cmap is not None:
                    # honest kills only: the test that failed must pass on the unmutated tree, alone
                    if not failed:
                        outcome = "unconfirmed"
                    for t in failed[:1]:
                        if t not in confirmed:
                            confirmed[t] = run_tests(copy, [t], 1, args.timeout, extra)[0] == "pass"
                        if not confirmed[t]:
                            outcome = "unconfirmed"
                        else:
                            with lock:
                                kills[x.module][t] = kills[x.module].get(t, 0) + 1
            finally:
                copies.put(copy)
            return {**rec, "outcome": outcome, "seconds": round(secs, 1), "killer": failed[:1],
                    "tail": tail if state != "pass" else ""}

        with concurrent.futures.ThreadPoolExecutor(max(1, args.jobs)) as pool:
            for i, r in enumerate(pool.map(one, every), 1):
                with lock:
                    results.append(r)
                    print(f"  [{i}/{len(every)}] {r['outcome']:16} {r['seconds']:5.0f} s {r['tests']:3} tests  "
                          f"{r['module']}:{r['line']} {r['op']}: {r['before']!r} -> {r['after']!r}", flush=True)
                    if args.json:  # after every mutant: a run cut short keeps what it found
                        args.json.write_text(json.dumps({"generated": generated, "results": results}, indent=1))
    print_summary(results, generated)
    print(f"\n{time.monotonic() - t0:.0f} s in all")
    return 0


def killed(r: dict) -> bool:
    return r["outcome"] in ("killed", "killed (timeout)")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a share k / n."""
    c = (k + z * z / 2) / (n + z * z)
    h = z * (k * (n - k) / n + z * z / 4) ** 0.5 / (n + z * z)
    return c - h, c + h


def print_summary(results: list[dict], generated: dict[str, int]) -> None:
    print("\n| module | generated | run | killed | survived | score |\n|---|---|---|---|---|---|")
    for m, g in generated.items():
        rs = [r for r in results if r["module"] == m]
        k = sum(killed(r) for r in rs)
        print(f"| {m} | {g} | {len(rs)} | {k} | {len(rs) - k} | " + (f"{100 * k / len(rs):.0f}% |" if rs else "– |"))
    k = sum(killed(r) for r in results)
    if results:
        lo, hi = wilson(k, len(results))
        print(f"| all (95% interval {100 * lo:.1f}–{100 * hi:.1f}%) | {sum(generated.values())} | {len(results)} | {k} | {len(results) - k} | {100 * k / len(results):.1f}% |")
    print(f"\nsurvivors ({len(results) - k}):")
    for r in results:
        if not killed(r):
            print(f"  {r['outcome']:12} {r['module']}:{r['line']} {r['op']}: {r['before']!r} -> {r['after']!r}")


if __name__ == "__main__":
    sys.exit(main())
