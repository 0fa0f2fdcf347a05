"""Benchmark the remote cache (issue 32) against DVC on the same bytes and the same S3 server.

    .venv/bin/python benchmarks/remote.py [--study DIR] [--profile smoke] [--repeat 3]
                                          [--dir /tmp/palmcast-remote-bench] [--dvc PATH]

``--study`` (default: this repository) must hold a complete store for ``--profile`` (a built
study: every stage up to date). A moto S3 server is started on 127.0.0.1 (a free port) and, per
repeat, into a fresh prefix of one bucket:

1. ``palmcast push`` of the plan's store (files/s, MB/s of what was sent);
2. ``dvc push`` of the same files (a copy of every file under the artifacts the plan names, added
   with ``dvc add`` beforehand, untimed), then ``dvc pull`` into a fresh DVC clone with no cache;
3. ``palmcast pull --all`` into a fresh clone (files/s, MB/s);
4. ``palmcast run --pull`` in another fresh clone (without the study's published reports): the
   time until the study is complete (every stage reused, the report published), after ``status
   --remote`` has checked that the remote supplies every stage (else the figure is skipped rather
   than timing a build);
5. ``palmcast status`` in the study with a remote configured (on a port where nothing listens)
   and without one, alternately, through the whole engine (``PALMCAST_FASTPATH=0``) and from
   the stamp.

The palmcast and DVC commands alternate, in the same run, against the same server; medians are
printed with the ratios, with the machine and its load average at start and end. DVC is looked
for at ``--dvc``, ``$PALMCAST_BENCH_DVC``, then ``PATH``; without it the DVC rows say so.

``--status-only --study DIR --profile P --status-repeat N`` times only item 5, in a project that
need not be built (the paper rehearsal's, ``/tmp/palmcast-rehearsal/project`` after
``benchmarks/epic_rehearsal.py --status-only``: ``status --profile paper`` over 145,000 files),
checking that every status gives the same answer. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IGNORE_NAMES = ("artifacts", "runs", ".palmcast", ".venv", ".git", "__pycache__", ".pytest_cache", ".ruff_cache",
                ".hypothesis", "*.egg-info")
IGNORE = shutil.ignore_patterns(*IGNORE_NAMES)
CREDS = {"AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench-secret", "AWS_DEFAULT_REGION": "us-east-1"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server() -> tuple[subprocess.Popen, str]:
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                         env={**os.environ, **CREDS}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 60
    while time.monotonic() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return p, f"http://127.0.0.1:{port}"
        except OSError:
            time.sleep(0.1)
    p.kill()
    raise SystemExit("benchmarks/remote.py: the moto server did not start")


def sh(argv: list[str], cwd: Path | None = None, env: dict[str, str] | None = None, check: bool = True) -> tuple[float, str]:
    t0 = time.perf_counter()
    p = subprocess.run(argv, cwd=cwd, env={**os.environ, **CREDS, **(env or {})}, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if check and p.returncode != 0:
        raise SystemExit(f"benchmarks/remote.py: {' '.join(argv)} exited {p.returncode}:\n{p.stdout[-2000:]}{p.stderr[-2000:]}")
    return dt, p.stdout + p.stderr


def palmcast(root: Path, *args: str, env: dict[str, str] | None = None, check: bool = True) -> tuple[float, str]:
    return sh([sys.executable, "-m", "palmcast.engine", "-C", str(root), *args], env=env, check=check)


def fresh_clone(src: Path, dest: Path, reports: bool = True) -> Path:
    """A copy of ``src`` without its store, records, caches or remotes (``reports=False``: nor its
    published reports, so that a run must publish them)."""
    if dest.exists():
        shutil.rmtree(dest)
    ignore = IGNORE if reports else shutil.ignore_patterns("reports", *IGNORE_NAMES)
    shutil.copytree(src, dest, ignore=ignore, symlinks=True)
    return dest


def store_files(study: Path, profile: str) -> tuple[list[Path], int]:
    """Every file of every artifact the profile's plan names (stages and shards), and their bytes."""
    sys.path.insert(0, str(REPO))
    from palmcast.engine.project import Project
    from palmcast.engine.remote import unit_labels

    project = Project.open(study)
    keyed = project.keymaker.keys(project.plan(profile))
    files = [p for k in unit_labels(keyed) if project.store.complete(k)
             for p in sorted(project.store.path(k).rglob("*")) if p.is_file()]
    return files, sum(p.stat().st_size for p in files)


SYNTH_STAGE = """
import os
def run(ctx):
    d = ctx.outputs["files"]
    d.mkdir()
    n, size = ctx.params["n"], ctx.params["size"]
    for i in range(ctx.shard.index, n, ctx.shard.count):
        sub = d / f"{i % 100:02d}"
        sub.mkdir(exist_ok=True)
        (sub / f"{i}.bin").write_bytes(i.to_bytes(8, "little") * (size // 8))
def merge(ctx):
    (ctx.outputs["files"]).mkdir()
    (ctx.outputs["files"] / "count").write_text(str(len(ctx.shard_outputs)))
"""


def make_synthetic(root: Path, n: int, size: int) -> Path:
    """A project whose one sharded stage writes ``n`` distinct files of ``size`` bytes, built."""
    if root.exists():
        shutil.rmtree(root)
    (root / "stages").mkdir(parents=True)
    (root / "pipeline.yaml").write_text(
        f"profiles:\n  smoke:\n    params: {{many: {{n: {n}, size: {size}}}}}\n"
        "stages:\n  many:\n    params: many\n    outputs: [files]\n    shards: 4\n")
    (root / "stages" / "many.py").write_text(SYNTH_STAGE)
    palmcast(root, "run", "-q", "-j", "2")
    return root


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


class _Rows(dict):
    """The timings, each printed as it is taken (a long benchmark on a loaded machine shows progress)."""

    def setdefault(self, label: str, default: list[float] | None = None) -> list[float]:  # type: ignore[override]
        xs = super().setdefault(label, [])
        return _Printing(label, xs)


class _Printing:
    def __init__(self, label: str, xs: list[float]) -> None:
        self.label, self.xs = label, xs

    def append(self, x: float) -> None:
        self.xs.append(x)
        print(f"  {time.strftime('%H:%M:%S')} {self.label}: {x:.3f} s", flush=True)


def med(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def status_only(study: Path, profile: str, repeat: int) -> None:
    """``status`` with a remote configured (where nothing listens) and without, alternating in
    pairs whose order flips, whole engine and from the stamp; medians, minima and the load."""
    load0 = os.getloadavg()
    print(f"machine: {cpu_model()}, {os.cpu_count()} CPUs; load average at start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    palmcast(study, "remote", "remove", "dead", check=False)
    rows: dict[str, list[float]] = _Rows()
    dead = f"http://127.0.0.1:{free_port()}"
    first: str | None = None
    try:
        for i in range(repeat):
            for with_remote in ((True, False) if i % 2 == 0 else (False, True)):
                if with_remote:
                    palmcast(study, "remote", "add", "dead", "s3://nowhere/x", "--endpoint-url", dead)
                for fast in ("0", "1"):  # untimed: the first status after the change leaves a new stamp
                    palmcast(study, "status", "--profile", profile, env={"PALMCAST_FASTPATH": fast})
                for fast in ("0", "1"):
                    dt, out = palmcast(study, "status", "--profile", profile, env={"PALMCAST_FASTPATH": fast})
                    first = first or out
                    if out != first:
                        raise SystemExit(f"benchmarks/remote.py: status changed its answer:\n{first}\n---\n{out}")
                    label = f"status {'whole engine' if fast == '0' else 'from its stamp'}, {'with' if with_remote else 'no'} remote"
                    rows.setdefault(label, []).append(dt)
                if with_remote:
                    palmcast(study, "remote", "remove", "dead")
    finally:
        palmcast(study, "remote", "remove", "dead", check=False)
    load1 = os.getloadavg()
    print(f"\nmedians over {repeat} alternations, wall seconds:")
    for label, xs in rows.items():
        print(f"  {label:45s} {med(xs):8.3f}  (min {min(xs):.3f}, max {max(xs):.3f})")
    for kind in ("whole engine", "from its stamp"):
        w, n = rows[f"status {kind}, with remote"], rows[f"status {kind}, no remote"]
        print(f"  status {kind}: with remote / without = {med(w) / med(n):.3f}x ({med(w) - med(n):+.4f} s; "
              f"minima {min(w):.3f} / {min(n):.3f})")
    print(f"load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=REPO)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", type=Path, default=Path("/tmp/palmcast-remote-bench"))
    ap.add_argument("--dvc", default=os.environ.get("PALMCAST_BENCH_DVC") or shutil.which("dvc"))
    ap.add_argument("--status-repeat", type=int, default=7)
    ap.add_argument("--dvc-repeat", type=int, default=None, metavar="N",
                    help="dvc push/pull in the first N repeats only (default: every repeat; DVC is slow on many files)")
    ap.add_argument("--synthetic", type=int, default=0, metavar="N",
                    help="instead of --study: a one-stage project in --dir writing N files of --size bytes (many small files)")
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--first-repeat", type=int, default=0, metavar="N",
                    help="number the repeats from N (an odd N starts with DVC: the order alternates by number)")
    ap.add_argument("--status-only", action="store_true",
                    help="only `status` with and without a remote configured, alternating (a study need not be built: "
                         "e.g. the paper rehearsal's project, benchmarks/epic_rehearsal.py)")
    a = ap.parse_args()
    if a.status_only:
        return status_only(a.study.resolve(), a.profile, a.status_repeat)
    work = a.dir
    work.mkdir(parents=True, exist_ok=True)
    study = make_synthetic(work / "synthetic", a.synthetic, a.size) if a.synthetic else a.study.resolve()
    if a.synthetic:
        a.profile = "smoke"
    load0 = os.getloadavg()
    _, out = palmcast(study, "status", "--profile", a.profile, env={"PALMCAST_FASTPATH": "0"})
    if "stale" in out:
        raise SystemExit(f"benchmarks/remote.py: {study} has stale stages in '{a.profile}'; build it first:\n{out}")
    files, nbytes = store_files(study, a.profile)
    print(f"machine: {cpu_model()}, {os.cpu_count()} CPUs; load average at start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(f"store of '{a.profile}': {len(files)} files, {nbytes / 1e6:.1f} MB (manifests included)")
    server, url = start_server()
    import boto3

    s3 = boto3.client("s3", endpoint_url=url, region_name="us-east-1",
                      aws_access_key_id=CREDS["AWS_ACCESS_KEY_ID"], aws_secret_access_key=CREDS["AWS_SECRET_ACCESS_KEY"])
    s3.create_bucket(Bucket="bench")
    dvc_src = None
    if a.dvc:
        dvc_src = work / "dvc-src"
        if dvc_src.exists():
            shutil.rmtree(dvc_src)
        (dvc_src / "data").mkdir(parents=True)
        for i, p in enumerate(files):
            d = dvc_src / "data" / os.path.relpath(p, study / "artifacts")
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, d)
            del i
        sh(["git", "init", "-q"], cwd=dvc_src)
        sh([a.dvc, "init", "-q"], cwd=dvc_src)
        sh([a.dvc, "add", "-q", "data"], cwd=dvc_src)
    rows: dict[str, list[float]] = _Rows()
    counts: dict[str, tuple[int, float]] = {}
    remotes_added: list[str] = []
    try:
        for r in range(a.first_repeat, a.first_repeat + a.repeat):
            name = f"bench{r}"
            palmcast(study, "remote", "add", name, f"s3://bench/palmcast{r}", "--endpoint-url", url)
            remotes_added.append(name)
            order = ["palmcast", "dvc"] if r % 2 == 0 else ["dvc", "palmcast"]
            for tool in order:
                if tool == "palmcast":
                    dt, out = palmcast(study, "push", "--profile", a.profile, "-r", name)
                    m = re.search(r"pushed (\d+) artifacts \((\d+) new objects, ([\d.]+) MB\)", out)
                    rows.setdefault("palmcast push", []).append(dt)
                    counts["palmcast push"] = (int(m.group(2)), float(m.group(3))) if m else (0, 0.0)
                elif dvc_src is not None and (a.dvc_repeat is None or r - a.first_repeat < a.dvc_repeat):
                    sh([a.dvc, "remote", "add", "-f", "-d", "s3", f"s3://bench/dvc{r}"], cwd=dvc_src)
                    sh([a.dvc, "remote", "modify", "s3", "endpointurl", url], cwd=dvc_src)
                    dt, _ = sh([a.dvc, "push", "-q"], cwd=dvc_src)
                    rows.setdefault("dvc push", []).append(dt)
            for tool in order:
                if tool == "palmcast":
                    c = fresh_clone(study, work / "clone-pull")
                    palmcast(c, "remote", "add", "b", f"s3://bench/palmcast{r}", "--endpoint-url", url)
                    dt, out = palmcast(c, "pull", "--all", "--profile", a.profile)
                    m = re.search(r"pulled (\d+) artifacts \((\d+) files, ([\d.]+) MB\)", out)
                    rows.setdefault("palmcast pull", []).append(dt)
                    counts["palmcast pull"] = (int(m.group(2)), float(m.group(3))) if m else (0, 0.0)
                elif dvc_src is not None and (a.dvc_repeat is None or r - a.first_repeat < a.dvc_repeat):
                    dc = work / "dvc-clone"
                    if dc.exists():
                        shutil.rmtree(dc)
                    dc.mkdir()
                    for f in ("data.dvc", ".gitignore", ".dvcignore"):
                        if (dvc_src / f).exists():
                            shutil.copyfile(dvc_src / f, dc / f)
                    shutil.copytree(dvc_src / ".dvc", dc / ".dvc", ignore=shutil.ignore_patterns("cache", "tmp"))
                    sh(["git", "init", "-q"], cwd=dc)
                    dt, _ = sh([a.dvc, "pull", "-q"], cwd=dc)
                    rows.setdefault("dvc pull", []).append(dt)
            c = fresh_clone(study, work / "clone-run", reports=False)
            palmcast(c, "remote", "add", "b", f"s3://bench/palmcast{r}", "--endpoint-url", url)
            t_status, out = palmcast(c, "status", "--profile", a.profile, "--remote")
            unsupplied = [ln for ln in out.splitlines() if ln.startswith("stale") and "can supply" not in ln]
            if unsupplied:
                print(f"run --pull skipped: the remote cannot supply {len(unsupplied)} stages, e.g. {unsupplied[0]}")
            else:
                dt, out = palmcast(c, "run", "--pull", "--profile", a.profile)
                ok = re.search(r"ok: 0 built, (\d+) reused", out)
                if not ok:
                    raise SystemExit(f"benchmarks/remote.py: run --pull built something:\n{out[-3000:]}")
                published = sorted(p.name for p in (c / "reports").rglob("report.md")) if (c / "reports").is_dir() else []
                print(f"  run --pull: {ok.group(0)}; reports published in the clone: {published or 'none'}")
                rows.setdefault("fresh clone: run --pull to a complete study", []).append(dt)
                rows.setdefault("fresh clone: status --remote (first, cold caches)", []).append(t_status)
        # status with and without a remote configured: the remote points where nothing listens
        for n in remotes_added:
            palmcast(study, "remote", "remove", n)
        remotes_added.clear()
        dead = f"http://127.0.0.1:{free_port()}"
        for i in range(a.status_repeat):
            for with_remote in ((True, False) if i % 2 == 0 else (False, True)):
                if with_remote:
                    palmcast(study, "remote", "add", "dead", "s3://nowhere/x", "--endpoint-url", dead)
                for fast in ("0", "1"):  # untimed: the first status after the change leaves a new stamp
                    palmcast(study, "status", "--profile", a.profile, env={"PALMCAST_FASTPATH": fast})
                for fast in ("0", "1"):
                    dt, out = palmcast(study, "status", "--profile", a.profile, env={"PALMCAST_FASTPATH": fast})
                    assert "stale" not in out, out
                    label = f"status {'whole engine' if fast == '0' else 'from its stamp'}, {'with' if with_remote else 'no'} remote"
                    rows.setdefault(label, []).append(dt)
                if with_remote:
                    palmcast(study, "remote", "remove", "dead")
    finally:
        for n in remotes_added:
            palmcast(study, "remote", "remove", n, check=False)
        server.kill()
        server.wait()
    load1 = os.getloadavg()
    print(f"\nmedians over {a.repeat} repeats (dvc: {a.dvc_repeat or a.repeat}, status: {a.status_repeat}), wall seconds:")
    for label, xs in rows.items():
        extra = ""
        tool = label.split(" ")[0]
        if label in ("palmcast push", "palmcast pull"):
            f, mb = counts[label]
            extra = (f"  store: {len(files) / med(xs):.0f} files/s, {nbytes / 1e6 / med(xs):.1f} MB/s; "
                     f"{'sent' if 'push' in label else 'fetched'} {f} distinct files, {mb:.1f} MB")
        elif label in ("dvc push", "dvc pull"):
            extra = f"  {len(files)} files, {nbytes / 1e6:.1f} MB: {len(files) / med(xs):.0f} files/s, {nbytes / 1e6 / med(xs):.1f} MB/s"
        print(f"  {label:55s} {med(xs):8.3f}  (min {min(xs):.3f}, max {max(xs):.3f}){extra}")
        del tool
    for verb in ("push", "pull"):
        p, d = rows.get(f"palmcast {verb}"), rows.get(f"dvc {verb}")
        if p and d:
            print(f"  {verb}: dvc / palmcast wall = {med(d) / med(p):.2f}x  (goal >= 3x)")
        elif p:
            print(f"  {verb}: dvc not found (--dvc, $PALMCAST_BENCH_DVC or PATH): no comparison")
    for kind in ("whole engine", "from its stamp"):
        w, n = rows.get(f"status {kind}, with remote"), rows.get(f"status {kind}, no remote")
        if w and n:
            print(f"  status {kind}: with remote / without = {med(w) / med(n):.3f}x ({med(w) - med(n):+.4f} s)")
    run = rows.get("fresh clone: run --pull to a complete study")
    if run:
        print(f"  fresh clone run --pull: {med(run):.1f} s (target <= 30 s)  {'met' if med(run) <= 30 else 'MISSED'}")
    print(f"load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print(json.dumps({k: med(v) for k, v in rows.items()}))


if __name__ == "__main__":
    main()
