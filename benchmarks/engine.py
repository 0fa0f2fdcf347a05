"""Benchmark the engine against DVC and Snakemake on the same 7-stage pipeline.

    .venv/bin/python benchmarks/engine.py [--repeat 5] [--dir /tmp/palmcast-bench] [--big-mib 200]

Builds a linear pipeline s1 -> ... -> s7 of 1 MiB artifacts whose first stage
reads a 200 MiB external input, and prints medians over ``--repeat`` runs of:
first run, no-op rerun, status, one-parameter change of the last stage, code
change of the last stage, status after touching the 200 MiB input (same
content); hashing MB/s on the 200 MiB file and on 10,000 small files; warm
status over a 10,000-file input; engine overhead per stage; and, interleaved with the
no-op and status commands, a bare interpreter (``python -c pass``, and ``python -I -S -c
pass`` without site or .pth files) as the baseline those are judged against (issue 19:
no-op and status within 30 ms of ``python -c pass``), and the standard-library modules every
command imports (``STDLIB_IMPORTS``), the floor under both. ``--study DIR`` also times a warm
``palmcast status`` in DIR (the study itself; target 0.1 s). The no-op and status figures are what a
user gets: the second identical command on is answered from its stamp (``palmcast/engine/fastpath.py``);
the same two commands with ``PALMCAST_FASTPATH=0`` (the whole engine) are timed beside them, and the
re-hash rate (a status after a touch minus the status just before it, both through the whole
engine, the median of those pairs) and the overhead per stage are taken against those. The summary prints every issue-19
figure (no-op, status, 10,000-file status, study status, re-hash rate, overhead per stage) with
its median wall and CPU seconds (user + sys), its difference from and ratio to ``python -c pass``
run alternately with it, and its target, met or MISSED; the load average at start and end. When ``dvc`` and
``snakemake`` are found (``PALMCAST_BENCH_DVC`` / ``PALMCAST_BENCH_SNAKEMAKE``,
else ``PATH``) the same scenarios run with them in the same process and the
ratios are printed; otherwise it says they were skipped. Not part of the tests.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
STAGES = 7
# what every palmcast command imports before it does anything of its own (argparse, json, pathlib and
# typing import re, enum and functools): a floor no status or no-op run can go below
STDLIB_IMPORTS = "import typing, re, argparse, json, pathlib, marshal, array, fcntl, blake3"

# One stage's work, the same for all three tools: read (at most 1 MiB of) the input,
# write 1 MiB derived from it and from the parameter (SHAKE-256 as a deterministic XOF).
WORK = '''
import hashlib, sys
def work(src, dst, param, salt):
    with open(src, "rb") as f:
        data = f.read(1 << 20)
    out = hashlib.shake_256(data + repr((param, salt)).encode()).digest(1 << 20)
    with open(dst, "wb") as f:
        f.write(out)
'''

LAST_CPU = [0.0]  # CPU seconds of the last timed() command
SALT = 0  # edited by the code-change scenario (the line below is rewritten)


def timed(cmd: list[str], cwd: Path, env: dict[str, str] | None = None, check: bool = True) -> float:
    # As installed software runs: byte-code caches written and used (pip compiles DVC's and
    # Snakemake's at install time; an editable palmcast writes its own on first use).
    env = dict(env if env is not None else os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    import resource

    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU seconds of the command (user + sys): far less sensitive to other load than wall time
    LAST_CPU[0] = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    if check and p.returncode != 0:
        raise SystemExit(f"benchmark: {' '.join(cmd)} failed in {cwd}:\n{p.stderr[-2000:]}")
    return dt


def median(fn: Callable[[int], float], repeat: int) -> float:
    return statistics.median(fn(i) for i in range(repeat))


def make_big(path: Path, mib: int) -> None:
    if path.exists() and path.stat().st_size == mib << 20:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    import hashlib

    with open(path, "wb") as f:
        for i in range(mib):
            f.write(hashlib.shake_256(i.to_bytes(8, "little")).digest(1 << 20))


def set_salt(stage_file: Path, salt: int) -> None:
    lines = stage_file.read_text().splitlines()
    lines = [f"SALT = {salt}" if ln.startswith("SALT = ") else ln for ln in lines]
    stage_file.write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------- palmcast


def palmcast_project(d: Path, big: Path) -> None:
    shutil.rmtree(d, ignore_errors=True)
    (d / "stages").mkdir(parents=True)
    (d / "data").mkdir()
    os.link(big, d / "data" / "big.bin") if big.stat().st_dev == (d / "data").stat().st_dev else shutil.copy(big, d / "data" / "big.bin")
    params = {f"s{i}": {"v": 1} for i in range(1, STAGES + 1)}
    stages = {}
    for i in range(1, STAGES + 1):
        stages[f"s{i}"] = {
            "entry": f"stages/s{i}.py",
            "params": f"s{i}",
            "inputs": {"x": "data/big.bin" if i == 1 else f"s{i - 1}.out"},
            "outputs": ["out"],
        }
        (d / "stages" / f"s{i}.py").write_text(
            "from stages.work import work\n\nSALT = 0\n\n\ndef run(ctx):\n"
            "    work(ctx.inputs['x'], ctx.outputs['out'], ctx.params['v'], SALT)\n"
        )
    (d / "stages" / "work.py").write_text(WORK)
    write_yaml(d / "pipeline.yaml", {"profiles": {"smoke": {"params": params}}, "stages": stages})


def write_yaml(p: Path, obj: object) -> None:
    import yaml

    p.write_text(yaml.safe_dump(obj, sort_keys=False))


def palmcast_cmd(d: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "palmcast.engine", "-C", str(d), *args]


def bench_palmcast(d: Path, big: Path, repeat: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    r: dict[str, float] = {}
    palmcast_project(d, big)

    def first(i: int) -> float:
        for sub in ("artifacts", "runs", ".palmcast"):
            shutil.rmtree(d / sub, ignore_errors=True)
        return timed(palmcast_cmd(d, "run", "-q"), d, env)

    r["first run"] = median(first, repeat)
    bare: list[float] = []
    nosite: list[float] = []
    stdlib: list[float] = []
    cpu: dict[str, list[float]] = {"bare": [], "nosite": [], "stdlib": [], "no-op rerun": [], "status": [],
                                   "no-op rerun, full engine": [], "status, full engine": []}
    full = dict(env, PALMCAST_FASTPATH="0")  # every command through the whole engine, no stamp

    def with_baseline(name: str, cmd: list[str], cmd_env: dict[str, str] = env) -> Callable[[int], float]:
        def one(i: int) -> float:  # interleaved, so load changes hit both alike
            bare.append(timed([sys.executable, "-c", "pass"], d, env))
            cpu["bare"].append(LAST_CPU[0])
            nosite.append(timed([sys.executable, "-I", "-S", "-c", "pass"], d, env))
            cpu["nosite"].append(LAST_CPU[0])
            stdlib.append(timed([sys.executable, "-c", STDLIB_IMPORTS], d, env))
            cpu["stdlib"].append(LAST_CPU[0])
            dt = timed(cmd, d, cmd_env)
            cpu[name].append(LAST_CPU[0])
            return dt
        return one

    r["no-op rerun"] = median(with_baseline("no-op rerun", palmcast_cmd(d, "run", "-q")), repeat)
    r["status"] = median(with_baseline("status", palmcast_cmd(d, "status")), repeat)
    r["no-op rerun, full engine"] = median(with_baseline("no-op rerun, full engine", palmcast_cmd(d, "run", "-q"), full), repeat)
    r["status, full engine"] = median(with_baseline("status, full engine", palmcast_cmd(d, "status"), full), repeat)
    r["_bare"] = statistics.median(bare)
    r["_nosite"] = statistics.median(nosite)
    r["_stdlib"] = statistics.median(stdlib)
    for k, v in cpu.items():
        r[f"_cpu {k}"] = statistics.median(v)

    import yaml

    spec = yaml.safe_load((d / "pipeline.yaml").read_text())

    def param(i: int) -> float:
        spec["profiles"]["smoke"]["params"][f"s{STAGES}"]["v"] = 100 + i
        write_yaml(d / "pipeline.yaml", spec)
        return timed(palmcast_cmd(d, "run", "-q"), d, env)

    r["param change (last stage)"] = median(param, repeat)

    def code(i: int) -> float:
        set_salt(d / "stages" / f"s{STAGES}.py", 1000 + i)
        return timed(palmcast_cmd(d, "run", "-q"), d, env)

    r["code change (last stage)"] = median(code, repeat)

    def touch(i: int, cmd_env: dict[str, str] = env) -> float:
        os.utime(d / "data" / "big.bin")
        time.sleep(0.15)  # past the stat cache's racy window, as in real use
        return timed(palmcast_cmd(d, "status"), d, cmd_env)

    extra_wall: list[float] = []
    extra_cpu: list[float] = []

    r["status after touch (200 MiB)"] = median(touch, repeat)
    for i in range(repeat):
        # the re-hash: a status after a touch minus the status just before it, both through the
        # whole engine, in pairs (two medians taken minutes apart differ by more than the hash takes)
        before = timed(palmcast_cmd(d, "status"), d, full)
        cpu_before = LAST_CPU[0]
        extra_wall.append(touch(i, full) - before)
        extra_cpu.append(LAST_CPU[0] - cpu_before)
    r["_rehash extra wall"] = statistics.median(extra_wall)
    r["_rehash extra cpu"] = statistics.median(extra_cpu)

    # Engine overhead per stage: a run that rebuilds all 7 stages with warm caches (spec,
    # code, packages, stat cache kept; artifacts removed), minus the stage functions' own
    # time, minus a no-op run (process start, imports, keys), divided by 7.
    def overhead(i: int) -> float:
        for sub in ("artifacts", "runs"):
            shutil.rmtree(d / sub, ignore_errors=True)
        wall = timed(palmcast_cmd(d, "run", "-q"), d, full)
        rec = json.loads(sorted((d / "runs").glob("*.json"))[-1].read_text())
        stage_time = sum(
            json.loads((d / "artifacts" / s["key"][:2] / s["key"] / "manifest.json").read_text())["duration_s"]
            for s in rec["stages"].values()
        )
        noop = timed(palmcast_cmd(d, "run", "-q"), d, full)  # both through the whole engine: its own overhead
        return (wall - stage_time - noop) / STAGES

    r["_overhead_per_stage"] = median(overhead, repeat)
    return r


def bench_hashing(d: Path, big: Path, repeat: int) -> dict[str, float]:
    from palmcast.engine.hashing import StatCache, hash_file

    out: dict[str, float] = {}
    size = big.stat().st_size
    hash_file(big)  # warm the page cache
    out["hash 200 MiB file (GB/s)"] = size / median(lambda i: _t(lambda: hash_file(big)), repeat) / 1e9
    many = d / "many"
    if not many.exists():
        many.mkdir(parents=True)
        for i in range(10_000):
            (many / f"{i // 100:03d}").mkdir(exist_ok=True)
            (many / f"{i // 100:03d}" / f"{i:05d}.bin").write_bytes(os.urandom(4096))
    total = 10_000 * 4096
    out["hash 10,000 small files (MB/s)"] = total / median(lambda i: _t(lambda: StatCache(None).tree(many)), repeat) / 1e6
    return out


def bench_study_status(study: Path, repeat: int) -> dict[str, float]:
    """Warm `palmcast status` in an existing project (the study), and a bare interpreter, interleaved."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    # run from REPO: `python -m` puts the working directory first on sys.path, and from the study's
    # own checkout that would time the study's copy of the engine instead of this one
    timed(palmcast_cmd(study, "status"), REPO, env)  # warm the caches
    return interleaved(palmcast_cmd(study, "status"), REPO, env, repeat)


def interleaved(cmd: list[str], cwd: Path, env: dict[str, str], repeat: int) -> dict[str, float]:
    """Median wall and CPU seconds of ``cmd`` and of ``python -c pass``, run alternately."""
    t: dict[str, list[float]] = {"wall": [], "cpu": [], "bare": [], "bare cpu": []}
    for _ in range(repeat):
        t["bare"].append(timed([sys.executable, "-c", "pass"], cwd, env))
        t["bare cpu"].append(LAST_CPU[0])
        t["wall"].append(timed(cmd, cwd, env))
        t["cpu"].append(LAST_CPU[0])
    return {k: statistics.median(v) for k, v in t.items()}


def bench_many_status(d: Path, repeat: int) -> dict[str, float]:
    """Warm `palmcast status` of a stage whose input is a directory of 10,000 files."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    p = d / "many-project"
    shutil.rmtree(p, ignore_errors=True)
    (p / "stages").mkdir(parents=True)
    (p / "data").mkdir()
    os.symlink(d / "many", p / "data" / "many")
    (p / "stages" / "count.py").write_text("import os\n\ndef run(ctx):\n    ctx.outputs['out'].write_text(str(sum(len(f) for _, _, f in os.walk(ctx.inputs['x']))))\n")
    write_yaml(p / "pipeline.yaml", {"profiles": {"smoke": {"params": {}}}, "stages": {"count": {"inputs": {"x": "data/many"}, "outputs": ["out"]}}})
    timed(palmcast_cmd(p, "run", "-q"), p, env)
    time.sleep(0.2)
    timed(palmcast_cmd(p, "status"), p, env)
    return interleaved(palmcast_cmd(p, "status"), p, env, repeat)


def _t(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


# ---------------------------------------------------------------- DVC


def bench_dvc(dvc: str, d: Path, big: Path, repeat: int) -> dict[str, float]:
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    env = dict(os.environ, DVC_NO_ANALYTICS="1")
    subprocess.run(["git", "init", "-q"], cwd=d, check=True)
    subprocess.run([dvc, "init", "-q"], cwd=d, check=True, env=env)
    subprocess.run([dvc, "config", "core.autostage", "false"], cwd=d, check=True, env=env)
    (d / "data").mkdir()
    shutil.copy(big, d / "data" / "big.bin")
    (d / "work.py").write_text(WORK)
    stages: dict[str, object] = {}
    for i in range(1, STAGES + 1):
        src = "data/big.bin" if i == 1 else f"out/s{i - 1}.bin"
        (d / f"s{i}.py").write_text(
            "import sys\nfrom work import work\n\nSALT = 0\n\nwork(sys.argv[1], sys.argv[2], float(sys.argv[3]), SALT)\n"
        )
        stages[f"s{i}"] = {"cmd": f"mkdir -p out && {sys.executable} s{i}.py {src} out/s{i}.bin ${{s{i}.v}}",
                           "deps": [f"s{i}.py", "work.py", src], "params": [f"s{i}.v"], "outs": [f"out/s{i}.bin"]}
    params = {f"s{i}": {"v": 1} for i in range(1, STAGES + 1)}
    write_yaml(d / "params.yaml", params)
    write_yaml(d / "dvc.yaml", {"stages": stages})
    r: dict[str, float] = {}

    def first(i: int) -> float:
        shutil.rmtree(d / "out", ignore_errors=True)
        shutil.rmtree(d / ".dvc" / "cache", ignore_errors=True)
        shutil.rmtree(d / ".dvc" / "tmp", ignore_errors=True)
        (d / "dvc.lock").unlink(missing_ok=True)
        return timed([dvc, "repro", "-q"], d, env)

    r["first run"] = median(first, repeat)
    r["no-op rerun"] = median(lambda i: timed([dvc, "repro", "-q"], d, env), repeat)
    r["status"] = median(lambda i: timed([dvc, "status", "-q"], d, env, check=False), repeat)

    def param(i: int) -> float:
        params[f"s{STAGES}"]["v"] = 100 + i
        write_yaml(d / "params.yaml", params)
        return timed([dvc, "repro", "-q"], d, env)

    r["param change (last stage)"] = median(param, repeat)

    def code(i: int) -> float:
        set_salt(d / f"s{STAGES}.py", 1000 + i)
        return timed([dvc, "repro", "-q"], d, env)

    r["code change (last stage)"] = median(code, repeat)

    def touch(i: int) -> float:
        os.utime(d / "data" / "big.bin")
        return timed([dvc, "status", "-q"], d, env, check=False)

    r["status after touch (200 MiB)"] = median(touch, repeat)
    return r


# ---------------------------------------------------------------- Snakemake


def bench_snakemake(smk: str, d: Path, big: Path, repeat: int) -> dict[str, float]:
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    (d / "data").mkdir()
    shutil.copy(big, d / "data" / "big.bin")
    (d / "work.py").write_text(WORK)
    rules = ['configfile: "config.yaml"\n', f'rule all:\n    input: "out/s{STAGES}.bin"\n']
    for i in range(1, STAGES + 1):
        src = "data/big.bin" if i == 1 else f"out/s{i - 1}.bin"
        (d / f"s{i}.py").write_text(
            "import sys\nfrom work import work\n\nSALT = 0\n\nwork(sys.argv[1], sys.argv[2], float(sys.argv[3]), SALT)\n"
        )
        rules.append(
            f'rule s{i}:\n    input: "{src}", "s{i}.py"\n    output: "out/s{i}.bin"\n'
            f'    params: v=lambda w: config["s{i}"]["v"]\n'
            f'    shell: "{sys.executable} s{i}.py {{input[0]}} {{output}} {{params.v}}"\n'
        )
    (d / "Snakefile").write_text("\n".join(rules))
    config = {f"s{i}": {"v": 1} for i in range(1, STAGES + 1)}
    write_yaml(d / "config.yaml", config)
    base = [smk, "-c1", "--quiet", "all"]
    r: dict[str, float] = {}

    def first(i: int) -> float:
        shutil.rmtree(d / "out", ignore_errors=True)
        shutil.rmtree(d / ".snakemake", ignore_errors=True)
        return timed(base, d)

    r["first run"] = median(first, repeat)
    r["no-op rerun"] = median(lambda i: timed(base, d), repeat)
    r["status"] = median(lambda i: timed([smk, "-c1", "-n", "--quiet", "all"], d), repeat)

    def param(i: int) -> float:
        config[f"s{STAGES}"]["v"] = 100 + i
        write_yaml(d / "config.yaml", config)
        return timed(base, d)

    r["param change (last stage)"] = median(param, repeat)

    def code(i: int) -> float:
        set_salt(d / f"s{STAGES}.py", 1000 + i)
        return timed(base, d)

    r["code change (last stage)"] = median(code, repeat)

    def touch(i: int) -> float:
        os.utime(d / "data" / "big.bin")
        return timed([smk, "-c1", "-n", "--quiet", "all"], d)

    r["status after touch (200 MiB)"] = median(touch, repeat)
    return r


def summary(pc: dict[str, float], hashing: dict[str, float], many: dict[str, float], study: dict[str, float] | None,
            big_mib: int) -> None:
    """Each issue-19 figure against its target and against ``python -c pass`` of the same run."""
    bare, bare_cpu = pc["_bare"], pc["_cpu bare"]
    extra, extra_cpu = pc["_rehash extra wall"], pc["_rehash extra cpu"]  # paired: see bench_palmcast
    rehash = big_mib * (1 << 20) / extra / 1e9 if extra > 0 else 0.0
    rows = [  # (figure, wall s, CPU s, bare wall, bare CPU, target text, met)
        ("no-op rerun", pc["no-op rerun"], pc["_cpu no-op rerun"], bare, bare_cpu,
         "<= python -c pass + 30 ms", pc["no-op rerun"] - bare <= 0.030),
        ("status", pc["status"], pc["_cpu status"], bare, bare_cpu,
         "<= python -c pass + 30 ms", pc["status"] - bare <= 0.030),
        ("no-op rerun, full engine", pc["no-op rerun, full engine"], pc["_cpu no-op rerun, full engine"], bare, bare_cpu,
         "(PALMCAST_FASTPATH=0: no target)", True),
        ("status, full engine", pc["status, full engine"], pc["_cpu status, full engine"], bare, bare_cpu,
         "(PALMCAST_FASTPATH=0: no target)", True),
        ("warm status, 10,000-file input", many["wall"], many["cpu"], many["bare"], many["bare cpu"],
         "<= 0.1 s", many["wall"] <= 0.1),
    ]
    if study:
        rows.append(("warm status of the study (--study)", study["wall"], study["cpu"], study["bare"],
                     study["bare cpu"], "<= 0.1 s", study["wall"] <= 0.1))
    print()
    print(f"{'figure (median)':<36}{'wall s':>9}{'CPU s':>9}{'- bare ms':>11}{'/ bare':>8}{'CPU - bare ms':>15}  target")
    for name, wall, cpu, b, bc, target, ok in rows:
        verdict = target if target.startswith("(") else f"{target}: {'met' if ok else 'MISSED'}"
        print(f"{name:<36}{wall:>9.3f}{cpu:>9.3f}{(wall - b) * 1000:>11.1f}{wall / b:>7.1f}x{(cpu - bc) * 1000:>15.1f}  {verdict}")
    print(f"{'bare python -c pass':<36}{bare:>9.3f}{bare_cpu:>9.3f}{'':>11}{'1.0x':>8}{'':>15}  (the baseline)")
    print(f"{'python -I -S -c pass':<36}{pc['_nosite']:>9.3f}{pc['_cpu nosite']:>9.3f}{(pc['_nosite'] - bare) * 1000:>11.1f}"
          f"{pc['_nosite'] / bare:>7.1f}x{(pc['_cpu nosite'] - bare_cpu) * 1000:>15.1f}  (no site, no .pth files)")
    label = "python -c 'import <CLI stdlib>'"
    print(f"{label:<36}{pc['_stdlib']:>9.3f}{pc['_cpu stdlib']:>9.3f}{(pc['_stdlib'] - bare) * 1000:>11.1f}"
          f"{pc['_stdlib'] / bare:>7.1f}x{(pc['_cpu stdlib'] - bare_cpu) * 1000:>15.1f}"
          f"  (the floor under status: {STDLIB_IMPORTS.removeprefix('import ')})")
    rate = hashing["hash 200 MiB file (GB/s)"]
    print(f"{'re-hash 200 MiB, in process':<36}{rate:>8.2f} GB/s{'':>28}  >= 5 GB/s: {'met' if rate >= 5 else 'MISSED'}")
    print(f"{'re-hash 200 MiB, status after touch':<36}"
          + (f"{rehash:>8.2f} GB/s (status + {extra * 1000:.0f} ms wall, + {extra_cpu * 1000:.0f} ms CPU)"
             if extra > 0 else "     n/a (no slower than status: noise)")
          + f"  >= 5 GB/s: {'met' if rehash >= 5 else 'MISSED'}")
    ov = pc["_overhead_per_stage"]
    print(f"{'engine overhead per stage':<36}{ov * 1000:>8.1f} ms{'':>29}  <= 20 ms: {'met' if ov <= 0.020 else 'MISSED'}")


def find_tool(env_var: str, name: str) -> str | None:
    p = os.environ.get(env_var)
    if p:
        return p if os.access(p, os.X_OK) else None
    return shutil.which(name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dir", type=Path, default=Path("/tmp/palmcast-bench"))
    ap.add_argument("--big-mib", type=int, default=200)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--study", type=Path, default=None, help="also time a warm `palmcast status` in this project")
    ap.add_argument("--vouch-before", type=Path, default=None, help="issue 34 instead: the smoke no-op and status "
                    "against the engine checked out in this directory (benchmarks/engine_store.py; add its options after --)")
    args, rest = ap.parse_known_args()
    if args.vouch_before is not None:  # its own module: this one is at the size a file should stay below
        from engine_store import main as store_main

        return store_main(["--before", str(args.vouch_before), "--repeat", str(args.repeat), *([x for x in rest if x != "--"] or ["--smoke"])])
    if rest:
        ap.error(f"unrecognized arguments: {' '.join(rest)}")
    d: Path = args.dir
    d.mkdir(parents=True, exist_ok=True)
    big = d / "big.bin"
    make_big(big, args.big_mib)
    results: dict[str, dict[str, float]] = {}
    print(f"benchmark: 7-stage linear pipeline, 1 MiB artifacts, {args.big_mib} MiB external input, median of {args.repeat}"
          f"; load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs", flush=True)
    results["palmcast"] = bench_palmcast(d / "palmcast", big, args.repeat)
    hashing = bench_hashing(d, big, args.repeat)
    many_status = bench_many_status(d, args.repeat)
    study = bench_study_status(args.study, args.repeat) if args.study else None
    for tool, env_var, fn in (("dvc", "PALMCAST_BENCH_DVC", bench_dvc), ("snakemake", "PALMCAST_BENCH_SNAKEMAKE", bench_snakemake)):
        exe = find_tool(env_var, tool)
        if exe is None:
            print(f"{tool}: not found (set {env_var} or put it on PATH); skipped")
            continue
        try:
            results[tool] = fn(exe, d / tool, big, args.repeat)
        except (SystemExit, OSError, subprocess.SubprocessError) as e:
            print(f"{tool}: failed, skipped ({str(e).splitlines()[0] if str(e) else type(e).__name__})")
    tools = list(results)
    scen = [k for k in results["palmcast"] if not k.startswith("_")]
    print()
    print(f"{'scenario (median s)':<32}" + "".join(f"{t:>12}" for t in tools) + "".join(f"{t + '/palmcast':>20}" for t in tools[1:]))
    for s in scen:  # the full-engine rows are palmcast's alone
        row = f"{s:<32}" + "".join(f"{results[t][s]:>12.3f}" if s in results[t] else f"{'-':>12}" for t in tools)
        row += "".join(f"{results[t][s] / results['palmcast'][s]:>19.1f}x" if s in results[t] else f"{'-':>20}" for t in tools[1:])
        print(row)
    print()
    for k, v in hashing.items():
        print(f"{k:<40} {v:,.1f}")
    print(f"{'engine overhead per stage (ms)':<40} {results['palmcast']['_overhead_per_stage'] * 1000:.1f}")
    summary(results["palmcast"], hashing, many_status, study, args.big_mib)
    if "dvc" in results:
        for s in ("no-op rerun", "status"):
            ratio = results["dvc"][s] / results["palmcast"][s]
            print(f"target {'met' if ratio >= 8 else 'MISSED'}: {s} >= 8x faster than DVC ({ratio:.1f}x)")
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps({"results": results, "hashing": hashing, "many_status_s": many_status,
                                         "study_status_s": study}, indent=1))


if __name__ == "__main__":
    main()
