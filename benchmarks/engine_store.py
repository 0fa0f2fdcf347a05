"""Benchmark (issue 34): what the store's vouching costs, against the engine before it.

    .venv/bin/python benchmarks/engine_store.py --before DIR [--repeat 7] [--smoke] [--rehearsal OUT]
    .venv/bin/python benchmarks/engine.py --vouch-before DIR ...   (the same, from the engine benchmark)

``DIR`` is a checkout of the baseline (``git worktree add DIR main``). Its ``palmcast/engine`` runs
against a copy of this project whose every other file is this project's own (hard links, so the
store is shared and the keys are the same: the engine files in a stage's code closure, ``__init__``,
``context`` and ``progress``, are unchanged), with its own ``.palmcast/`` caches, since the two engines'
cache formats differ. Before and after are timed alternately, with ``python -c pass`` between
them, so that load changes hit both alike; medians of wall and CPU seconds (user + sys).

- ``--smoke``: this project's smoke study, built (``artifacts/latest/smoke.json``): a no-op
  ``palmcast run`` as users get it (the second identical command is answered from its stamp), the
  same through the whole engine (``PALMCAST_FASTPATH=0``), the first no-op after ``checked.bin``
  is removed (every reused artifact checked in full: after, every byte of every file hashed once),
  and ``status`` through the whole engine. Target: the no-op within 10% of before.
- ``--rehearsal OUT``: the paper rehearsal of ``benchmarks/epic_rehearsal.py`` (its full-scale
  download under ``OUT``, written if missing), warm ``palmcast status --profile paper``.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SKIP = {".git", ".venv", ".palmcast", "runs", "__pycache__"}


def clone(src: Path, dest: Path, before: Path) -> Path:
    """``src`` hard-linked into ``dest`` (its store and data shared), with ``before``'s engine copied in."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for e in src.iterdir():
        if e.name not in SKIP:
            subprocess.run(["cp", "-al", str(e), str(dest / e.name)], check=True)
    shutil.rmtree(dest / "palmcast" / "engine")
    shutil.copytree(before / "palmcast" / "engine", dest / "palmcast" / "engine",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def timed(proj: Path, *args: str, **extra_env: str) -> tuple[float, float]:
    """(wall s, CPU s) of one ``palmcast ARGS`` in ``proj`` with ``proj``'s engine."""
    env = dict(os.environ, PYTHONPATH=str(proj), **extra_env)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed software runs: byte-code caches used
    cmd = [sys.executable, *(["-c", "pass"] if args == ("pass",) else ["-m", "palmcast.engine", "-C", str(proj), *args])]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=proj)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{proj}: palmcast {' '.join(args)} failed: {p.stderr.strip()[-400:]}")
    return dt, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def compare(pairs: dict[str, Path], scenarios: dict[str, tuple[tuple[str, ...], dict[str, str], bool]],
            repeat: int) -> dict[str, dict[str, tuple[float, float]]]:
    """``scenario -> side -> (median wall, median CPU)``; a scenario's flag: remove checked.bin first."""
    got: dict[str, dict[str, list[tuple[float, float]]]] = {s: {k: [] for k in [*pairs, "python -c pass"]} for s in scenarios}
    for proj in pairs.values():  # warm-up: caches and stamps written by each engine
        for args, env, _ in scenarios.values():
            timed(proj, *args, **env)
        time.sleep(0.2)
        for args, env, _ in scenarios.values():
            timed(proj, *args, **env)
    for _ in range(repeat):
        for name, (args, env, cold) in scenarios.items():
            for side, proj in pairs.items():
                if cold:
                    (proj / ".palmcast" / "checked.bin").unlink(missing_ok=True)
                got[name][side].append(timed(proj, *args, **env))
                got[name]["python -c pass"].append(timed(proj, "pass"))
            if cold:  # leave both vouched again for the next scenario
                time.sleep(0.2)
                for proj in pairs.values():
                    timed(proj, *args, **env)
    return {s: {k: (statistics.median(t for t, _ in v), statistics.median(c for _, c in v)) for k, v in sides.items()}
            for s, sides in got.items()}


def report(title: str, res: dict[str, dict[str, tuple[float, float]]], target: set[str]) -> None:
    print(f"\n{title}  (median wall s / CPU s; after/before)")
    for s, sides in res.items():
        (bw, bc), (aw, ac), (pw, pc) = sides["before"], sides["after"], sides["python -c pass"]
        verdict = ("  target <= 1.10: " + ("met" if aw / bw <= 1.10 else "MISSED")) if s in target else ""
        print(f"  {s:<44} before {bw:.3f} / {bc:.3f}   after {aw:.3f} / {ac:.3f}   "
              f"ratio {aw / bw:.2f} / {ac / bc:.2f}   (python -c pass {pw:.3f} / {pc:.3f}){verdict}")


def smoke(before: Path, repeat: int, shaped: Path | None = None) -> None:
    """The smoke study in this checkout (``shaped``: a store of its shape instead, ``smoke_shaped``)."""
    if shaped is not None:  # a project's engine is the one on its PYTHONPATH: give it this checkout's
        (shaped / "palmcast").mkdir(parents=True, exist_ok=True)
        if not (shaped / "palmcast" / "engine").exists():
            shutil.copytree(REPO / "palmcast" / "engine", shaped / "palmcast" / "engine", ignore=shutil.ignore_patterns("__pycache__"))
            (shaped / "palmcast" / "__init__.py").write_text("")
    root = REPO if shaped is None else smoke_shaped(shaped)
    if not (root / "artifacts" / "latest" / "smoke.json").is_file():
        raise SystemExit("build the smoke study first: palmcast run")
    other = clone(root, root.parent / "proj-before", before)
    pairs = {"before": other, "after": root}
    whole = {"PALMCAST_FASTPATH": "0"}
    res = compare(pairs, {
        "no-op run (front door, as users get it)": (("run", "-q"), {}, False),
        "no-op run (whole engine)": (("run", "-q"), whole, False),
        "first no-op run after checked.bin removed": (("run", "-q"), whole, True),
        "status (whole engine)": (("status",), whole, False),
    }, repeat)
    report("smoke study" if shaped is None else f"a store shaped like the smoke study's ({root})", res, {"no-op run (front door, as users get it)", "no-op run (whole engine)"})


SHAPED_STAGE = """
def run(ctx):
    out = ctx.outputs["out"]
    n, per = ctx.params["files"], ctx.params["per_dir"]
    for i in range(n):
        d = out / f"d{i // per:03d}"
        d.mkdir(parents=True, exist_ok=True)
        (d / f"f{i:05d}.bin").write_bytes(bytes([i % 251]) * (64 + i % 512))
"""


def smoke_shaped(root: Path, stages: int = 29, big: int = 10_000) -> Path:
    """A project shaped like the smoke study's store, built in seconds: ``stages`` artifacts in a
    chain, the first with ``big`` files in directories of 100 (the synthesize shards' output), the
    others with 24 files each (about 10,700 files in all, as the smoke study's 29 artifacts)."""
    if (root / "artifacts" / "latest" / "smoke.json").is_file():
        return root
    (root / "stages").mkdir(parents=True, exist_ok=True)
    (root / "stages" / "s.py").write_text(SHAPED_STAGE)
    lines = ["profiles:", "  smoke:", "    params:"]
    lines += [f"      s{i}: {{files: {big if i == 0 else 24}, per_dir: {100 if i == 0 else 8}, salt: {i}}}" for i in range(stages)]
    lines.append("stages:")
    for i in range(stages):
        lines += [f"  s{i}:", "    entry: stages/s.py:run", f"    params: s{i}", "    outputs: [out]"]
        if i:
            lines.append(f"    inputs: {{up: s{i - 1}.out}}")
    (root / "pipeline.yaml").write_text("\n".join(lines) + "\n")
    timed(root, "run", "-q")
    return root


def seed_caches(src: Path, dest: Path) -> None:
    """Give ``dest``'s engine the stat and tree caches that ``src``'s built (their paths moved to
    ``dest``): the rehearsal's cold status hashes 145,000 files for three minutes, once is enough.
    The baseline reads these files as they are (``marshal.loads`` ignores the CRC trailer)."""
    import json
    import marshal

    import blake3

    (dest / ".palmcast" / "trees").mkdir(parents=True, exist_ok=True)
    a, b = str(src), str(dest)
    for f in (src / ".palmcast" / "trees").glob("*.bin"):
        magic, version, root, table = marshal.loads(f.read_bytes())
        if root == a or root.startswith(a + "/"):
            root = b + root[len(a):]
            name = blake3.blake3(root.encode("utf-8", "surrogateescape")).hexdigest()[:24]
            (dest / ".palmcast" / "trees" / f"{name}.bin").write_bytes(marshal.dumps((magic, version, root, table)))
    sc = json.loads((src / ".palmcast" / "statcache.json").read_text())
    sc["entries"] = {(b + k[len(a):] if k.startswith(a + "/") else k): v for k, v in sc["entries"].items()}
    (dest / ".palmcast" / "statcache.json").write_text(json.dumps(sc))


def rehearsal(out: Path, before: Path, repeat: int, prepare_only: bool = False) -> None:
    sys.path.insert(0, str(REPO))
    import epic_rehearsal as er  # benchmarks/ is on sys.path as this script's directory

    ann = out / "annotations"
    if not (ann / er.VIDEO_INFO_FILE).is_file():
        videos = er.write_annotations(ann)
        er.write_sparse_videos(out / "epic", videos, 2.0e4)
    _, lists, _ = er.plan(ann, er.paper_clip_config())
    er.write_pickles(out / "frankmocap", lists)
    if prepare_only:
        return
    after = er.project_copy(out)
    t0 = time.perf_counter()
    timed(after, "status", "--profile", "paper")  # cold: every pickle hashed
    print(f"cold status (after's engine): {time.perf_counter() - t0:.1f} s")
    other = clone(after, out / "project-before", before)
    time.sleep(0.2)
    seed_caches(after, other)
    res = compare({"before": other, "after": after}, {"status --profile paper (warm)": (("status", "--profile", "paper"), {}, False)}, repeat)
    report(f"paper rehearsal ({out})", res, set())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="a checkout of the baseline engine (e.g. main)")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--shaped", type=Path, default=None, help="with --smoke: a store of the smoke study's shape built here instead")
    ap.add_argument("--rehearsal", type=Path, default=None, help="the rehearsal's download (written if missing)")
    ap.add_argument("--prepare-only", action="store_true", help="only write the rehearsal's download")
    args = ap.parse_args(argv)
    print(f"{os.uname().nodename}, {os.cpu_count()} CPUs, load average at start {os.getloadavg()[0]:.2f}")
    if args.smoke:
        smoke(args.before.resolve(), args.repeat, args.shaped)
    if args.rehearsal is not None:
        rehearsal(args.rehearsal, args.before.resolve(), args.repeat, args.prepare_only)
    print(f"\nload average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
