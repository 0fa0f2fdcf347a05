"""Benchmark: the local executor against Ray (1 and 2 workers), and what it implies for N nodes.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/executors.py [--repeat 3] [--profile tiny]``;
``--only overhead`` runs part 2 alone (no study is built: seconds, not minutes).

In a temporary copy of the repository (own store), with the profile's upstream stages
built once by the local executor:

1. wall time of rebuilding the ``features`` stage and the ``trials`` stage (``--force``),
   with the local executor at ``-j 1`` / ``-j 2`` and with Ray on a local instance of 1 and
   2 worker CPUs (connected once, outside the timing; its start is printed separately);
2. engine overhead per unit: a 40-shard stage whose function writes one byte, minus a
   no-op run, divided by the 41 units (target <= 5 ms locally, <= 20 ms with Ray);
3. a projection to a cluster of N nodes: the paper profile's units (its DAG and shard
   counts, and again with every sharded stage split into N shards) list-scheduled over N
   one-unit-at-a-time nodes, each unit costing its stage's measured per-unit time from (1)
   and the Ray run record, plus the measured Ray overhead per unit.

Prints medians over ``--repeat`` runs, ratios against the local ``-j 1`` baseline of the
same run and against each target (overhead / target: <= 1 meets it), and the load average
before and after.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

from palmcast.engine.cli import entry  # noqa: E402

IGNORE = shutil.ignore_patterns(".venv", ".git", "artifacts", "runs", "reports", ".palmcast", "__pycache__",
                                ".pytest_cache", ".ruff_cache", ".hypothesis")
TINY_STAGE = "def run(ctx):\n    ctx.outputs['out'].write_text('x')\n\n\ndef merge(ctx):\n    ctx.outputs['out'].write_text('m')\n"
OVERHEAD_SHARDS = 40


def palmcast(root: Path, *args: str) -> dict:
    """``palmcast run --json -q`` in this process (so a Ray connection made here is reused)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = entry(["-C", str(root), "run", "--json", "-q", *args])
    if code != 0:
        raise SystemExit(f"palmcast run {' '.join(args)} failed ({code}): {err.getvalue()[-2000:]}")
    return json.loads(out.getvalue())


def timed(root: Path, args: list[str], repeat: int) -> tuple[float, dict]:
    walls, rec = [], {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = palmcast(root, *args)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), rec


class RayInstance:
    """A local Ray instance of ``cpus`` worker CPUs, started outside the timings."""

    def __init__(self, cpus: int) -> None:
        import ray

        self.ray = ray
        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=cpus, object_store_memory=128 * 1024**2, include_dashboard=False,
                 log_to_driver=False, logging_level="WARNING")
        self.start_s = time.perf_counter() - t0

    def close(self) -> None:
        self.ray.shutdown()


def executors(repeat: int):
    """(label, extra run arguments, a context that starts/stops Ray) for each configuration."""
    yield "local -j 1", ["-j", "1"], None
    yield "local -j 2", ["-j", "2"], None
    yield "ray 1 worker", ["--executor", "ray"], 1
    yield "ray 2 workers", ["--executor", "ray"], 2


def stage_times(root: Path, profile: str, repeat: int, trials: list[str]) -> tuple[dict, dict, dict]:
    """{(stage, executor): median wall}, {executor: Ray start s}, {stage: per-unit s from the Ray 1-worker record}."""
    walls: dict[tuple[str, str], float] = {}
    starts: dict[str, float] = {}
    per_unit: dict[str, float] = {}
    for label, extra, cpus in executors(repeat):
        inst = RayInstance(cpus) if cpus else None
        try:
            if inst:
                starts[label] = inst.start_s
            for stage, names in (("features", ["features"]), ("trials", trials)):
                force = [a for n in names for a in ("--force", n)]
                w, rec = timed(root, ["--profile", profile, *names, *force, *extra], repeat)
                walls[(stage, label)] = w
                if label == "ray 1 worker":
                    per_unit.update(unit_costs(rec))
        finally:
            if inst:
                inst.close()
    return walls, starts, per_unit


def unit_costs(rec: dict) -> dict[str, float]:
    """Median seconds per unit of each built stage template (``T`` for a stage or shard, ``T#merge``)."""
    got: dict[str, list[float]] = {}
    for name, st in rec["stages"].items():
        if st["action"] != "built":
            continue
        for uid, u in (st.get("units") or {}).items():
            got.setdefault(name.split("[")[0] + ("#merge" if uid.endswith("#merge") else ""), []).append(u["duration_s"])
    return {k: statistics.median(v) for k, v in got.items()}


def print_overhead(ov: dict[str, tuple[float, float]], repeat: int) -> None:
    print(f"\nengine overhead per unit ({OVERHEAD_SHARDS} trivial shards + merge, net of a no-op run; "
          f"median of {repeat}). CPU: this process and its waited-for children (the local workers); "
          "a Ray worker's CPU is not counted, so for Ray it is the driver's share only:")
    print("| executor | wall ms per unit | target ms | wall / target | x local -j 1 | CPU ms per unit | CPU / target |")
    print("|---|---|---|---|---|---|---|")
    base = ov["local -j 1"][0]
    for label, (wall, cpu) in ov.items():
        target = 0.020 if label.startswith("ray") else 0.005
        print(f"| {label} | {wall * 1000:.1f} | {target * 1000:.0f} | {wall / target:.2f} | {wall / base:.2f} "
              f"| {cpu * 1000:.1f} | {cpu / target:.2f} |")


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def overhead(tmp: Path, repeat: int) -> dict[str, tuple[float, float]]:
    """Engine (wall, CPU) seconds per unit: (rebuild of 40 trivial shards + merge - no-op run) / 41."""
    root = tmp / "overhead"
    (root / "stages").mkdir(parents=True)
    (root / "stages" / "t.py").write_text(TINY_STAGE)
    (root / "pipeline.yaml").write_text(
        f"profiles: {{smoke: {{}}}}\nstages:\n  t: {{entry: stages/t.py, outputs: [out], shards: {OVERHEAD_SHARDS}}}\n")
    units = OVERHEAD_SHARDS + 1
    out: dict[str, tuple[float, float]] = {}
    for label, extra, cpus in executors(repeat):
        inst = RayInstance(cpus) if cpus else None
        try:
            palmcast(root, *extra)  # warm: caches, and Ray's workers started
            c0 = _cpu()
            noop, _ = timed(root, list(extra), repeat)
            noop_cpu = (_cpu() - c0) / repeat
            walls, cpus_used = [], []
            for _ in range(repeat):
                shutil.rmtree(root / "artifacts")
                t0, c0 = time.perf_counter(), _cpu()
                palmcast(root, *extra)
                walls.append(time.perf_counter() - t0)
                cpus_used.append(_cpu() - c0)
            out[label] = ((statistics.median(walls) - noop) / units, (statistics.median(cpus_used) - noop_cpu) / units)
        finally:
            if inst:
                inst.close()
    return out


def paper_units(shards: int | None) -> tuple[dict[str, list[str]], dict[str, str]]:
    """The paper profile's units: {unit: deps}, {unit: stage}; ``shards`` overrides every shard count."""
    from palmcast.engine.project import Project

    project = Project.open(REPO)
    plan = project.plan("paper")
    deps: dict[str, list[str]] = {}
    stage_of: dict[str, str] = {}
    final: dict[str, str] = {}
    for name, inst in plan.instances.items():
        up = [final[u] for u in inst.upstream]
        n = shards if (shards and inst.shards) else inst.shards
        if n:
            ids = [f"{name}#{i}" for i in range(n)]
            for i in ids:
                deps[i], stage_of[i] = list(up), inst.template
            deps[f"{name}#merge"], stage_of[f"{name}#merge"] = up + ids, inst.template + "#merge"
            final[name] = f"{name}#merge"
        else:
            deps[name], stage_of[name] = up, inst.template
            final[name] = name
    return deps, stage_of


def makespan(deps: dict[str, list[str]], cost: dict[str, float], nodes: int) -> float:
    """List scheduling in plan order: each node runs one unit at a time."""
    free = [0.0] * nodes
    end: dict[str, float] = {}
    for u in deps:  # already topological
        ready = max((end[d] for d in deps[u]), default=0.0)
        i = min(range(nodes), key=lambda k: max(free[k], ready))
        start = max(free[i], ready)
        end[u] = free[i] = start + cost[u]
    return max(end.values())


def project(per_unit: dict[str, float], ray_overhead: float, base_shards: dict[str, int]) -> None:
    print("\nprojection: the paper profile's units over N nodes (tiny's per-unit costs, + Ray overhead per unit)")
    print("| nodes | paper shards: makespan s | speed-up | shards = N: makespan s | speed-up |")
    print("|---|---|---|---|---|")
    ref = {}
    for n in (1, 2, 4, 8, 16, 32):
        row = [str(n)]
        for mode in ("paper", "scaled"):
            deps, stage_of = paper_units(n if mode == "scaled" else None)
            cost = {}
            for u, st in stage_of.items():
                base = st.replace("#merge", "")
                unit = per_unit.get(st, per_unit.get(base, 0.0))
                if mode == "scaled" and not st.endswith("#merge") and base in base_shards:
                    unit *= base_shards[base] / n  # the stage's work split over n shards
                cost[u] = unit + ray_overhead
            m = makespan(deps, cost, n)
            ref.setdefault(mode, m)
            row += [f"{m:.1f}", f"{ref[mode] / m:.2f}x"]
        print("| " + " | ".join(row) + " |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--trials", default="*", help="trials variants to rebuild, comma-separated (default: all)")
    ap.add_argument("--only", choices=("all", "overhead"), default="all",
                    help="overhead: only the engine overhead per unit (no study built)")
    ap.add_argument("--root", type=Path, default=None,
                    help="a copy of the repository with the profile already built (copied again, so it is not touched)")
    args = ap.parse_args()
    load0 = os.getloadavg()
    if args.only == "overhead":
        with tempfile.TemporaryDirectory() as td:
            print_overhead(overhead(Path(td), args.repeat), args.repeat)
        print(f"\nload average before {load0[0]:.1f}, after {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
        return
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        root = tmp / "study"
        t0 = time.perf_counter()
        if args.root is not None:
            shutil.copytree(args.root, root, symlinks=True, ignore=shutil.ignore_patterns(".palmcast", "__pycache__"))
            for sub in ("palmcast", "stages", "pipeline.yaml", "benchmarks"):  # this checkout's code
                src, dst = REPO / sub, root / sub
                if src.is_dir():
                    shutil.rmtree(dst, ignore_errors=True)
                    shutil.copytree(src, dst, ignore=IGNORE)
                else:
                    shutil.copyfile(src, dst)
        else:
            shutil.copytree(REPO, root, ignore=IGNORE)
        build = palmcast(root, "--profile", args.profile, "-j", "2")
        print(f"study build (local -j 2, profile {args.profile}): {time.perf_counter() - t0:.1f} s"
              + (f" (from {args.root})" if args.root else ""))
        if args.root is not None:  # the given study's own build record holds the unit costs
            last = sorted((args.root / "runs").glob("*.json"))
            build = max((json.loads(p.read_text()) for p in last), key=lambda r: sum(s["action"] == "built" for s in r["stages"].values()))
        trials = ["trials"] if args.trials == "*" else [f"trials[{v}]" for v in args.trials.split(",")]
        print(f"trials rebuilt: {', '.join(trials)}")
        walls, starts, ray_units = stage_times(root, args.profile, args.repeat, trials)
        per_unit = {**unit_costs(build), **ray_units}  # features and trials as Ray ran them
        print(f"\n| stage (median of {args.repeat}, s) | local -j 1 | local -j 2 | ray 1 worker | ray 2 workers | ray 2 / local -j 2 |")
        print("|---|---|---|---|---|---|")
        for stage in ("features", "trials"):
            w = [walls[(stage, label)] for label, _, _ in executors(args.repeat)]
            print(f"| {stage} | " + " | ".join(f"{x:.2f}" for x in w) + f" | {w[3] / w[1]:.2f} |")
        print("Ray start (outside the timings): " + ", ".join(f"{k} {v:.1f} s" for k, v in starts.items()))
        ov = overhead(tmp, args.repeat)
        print_overhead(ov, args.repeat)
        from palmcast.engine.project import Project

        shards = {i.template: i.shards for i in Project.open(REPO).plan("paper").instances.values() if i.shards}
        project(per_unit, ov["ray 1 worker"][0], shards)
    print(f"\nload average before {load0[0]:.1f}, after {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
