"""The whole study on "another CPU", emulated on this one: where its bytes part, and how far its counts move.

    MUJOCO_GL=egl .venv/bin/python benchmarks/cpu_spread_study.py [--profile smoke] [-j 2]
        [--setting no-avx2|native] [--reference run|committed|DIR] [--keep DIR] [--json OUT]

``benchmarks/cpu_spread.py`` forces one kernel choice at a time on a few computations. This
script forces all of them at once on the study itself, from an empty store: each of numpy,
OpenBLAS, torch's ATen, MKL and oneDNN, OpenCV and Mesa llvmpipe is told to run the kernels a CPU without AVX2
and FMA would (``--setting no-avx2``, the SIMD level of Sandy and Ivy Bridge; MuJoCo offers no
such choice and runs its own build as on any x86-64 CPU). The emulated study runs in a clone
of ``HEAD`` under that environment; the reference is the same clone run natively in the same
session (``--reference run``, twice the time) or the committed ``reports/<profile>/results.json``
(``--reference committed``, valid where that report was made on this CPU family), or a project
already built from an empty store at the same commit (``--reference DIR``: its latest run of the
profile; stage by stage as with ``run``). ``--setting native`` is no emulation: it runs the study
with ``--kernels native``, each library's own choice for this CPU, which on an AVX-512 CPU is
the AVX-512 kernels that the default cap (``x86-64-v3``) keeps out.

It prints, per stage, whether its outputs are byte-identical to the reference's (the first stage
that differs is where the kernels start to matter), and per method the success counts of both
runs with the cells that moved. Same keys on both sides: the keys do not depend on the CPU.
Figures: docs/findings/2026-12-17-cpu-spread-study.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from palmcast.engine.store import Store  # noqa: E402

SETTINGS: dict[str, dict[str, str]] = {
    "no-avx2": {
        "NPY_DISABLE_CPU_FEATURES": "X86_V3",  # numpy's dispatched loops at their X86_V2 baseline (SSE4.2)
        "OPENBLAS_CORETYPE": "Sandybridge",  # OpenBLAS's AVX kernels, no FMA
        "ATEN_CPU_CAPABILITY": "default",  # torch's ATen without its AVX2 / AVX-512 kernels
        "MKL_ENABLE_INSTRUCTIONS": "AVX",  # MKL (torch's BLAS) at AVX
        "ONEDNN_MAX_CPU_ISA": "AVX",  # oneDNN (torch's convolutions) JIT-compiles for AVX
        "OPENCV_CPU_DISABLE": "AVX2,FMA3,AVX_VNNI",  # OpenCV's dispatched loops up to AVX
        "LP_NATIVE_VECTOR_WIDTH": "128",  # llvmpipe's 128-bit vectors
    },
    "native": {},  # no variable: `--kernels native` (ARGS) lets each library choose for this CPU
}
ARGS: dict[str, list[str]] = {"no-avx2": [], "native": ["--kernels", "native"]}


def clone(dest: Path) -> str:
    """A clone of this repository's ``HEAD`` at ``dest``; returns the commit."""
    subprocess.run(["git", "clone", "--quiet", "--local", "--no-hardlinks", str(ROOT), str(dest)], check=True)
    return subprocess.run(["git", "-C", str(dest), "rev-parse", "HEAD"], check=True, capture_output=True,
                          text=True).stdout.strip()


def run_study(project: Path, profile: str, jobs: int, extra_env: dict[str, str], args: list[str] = ()) -> float:
    """``palmcast run --profile PROFILE -j JOBS [ARGS]`` in ``project`` from an empty store; wall seconds."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **extra_env)
    env["PYTHONPATH"] = str(project)  # the clone's palmcast, not the editable install's
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "palmcast.engine", "run", "--profile", profile, "-j", str(jobs), "-q", *args],
                       cwd=project, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-15:])
        raise SystemExit(f"cpu_spread_study: the study failed in {project} (exit {p.returncode}):\n{tail}")
    return time.monotonic() - t0


def stage_outputs(project: Path, profile: str) -> dict[str, dict]:
    """Per stage instance of the profile's latest run: its key and its outputs' digests (file -> digest)."""
    store = Store(project)
    out: dict[str, dict] = {}
    for name, entry in store.latest(profile).items():
        manifest = store.manifest(entry["key"])
        files = {f"{o}/{f}": v[1] for o, spec in manifest["outputs"].items() for f, v in spec["files"].items()}
        out[name] = {"key": entry["key"], "digests": {o: spec["digest"] for o, spec in manifest["outputs"].items()},
                     "files": files}
    return out


def compare_stages(ref: dict[str, dict], other: dict[str, dict]) -> list[dict]:
    rows = []
    for name in sorted(ref):
        a, b = ref[name], other.get(name)
        if b is None:
            rows.append({"stage": name, "same_key": False, "identical": False, "files_differing": None, "files": 0})
            continue
        differing = sum(1 for f, d in a["files"].items() if b["files"].get(f) != d) + \
            sum(1 for f in b["files"] if f not in a["files"])
        rows.append({"stage": name, "same_key": a["key"] == b["key"], "identical": a["digests"] == b["digests"],
                     "files_differing": differing, "files": len(a["files"])})
    return rows


def compare_trials(ref: Path, other: Path, profile: str) -> list[dict]:
    """Per trials stage: trials whose outcome differs, and whose final object state differs at all."""
    stores = [Store(ref), Store(other)]
    latest = [st.latest(profile) for st in stores]
    rows = []
    for stage in sorted(s for s in latest[0] if s.startswith("trials[")):
        a, b = (list(csv.DictReader((st.path(lt[stage]["key"]) / "trials" / "trials.csv").open()))
                for st, lt in zip(stores, latest, strict=True))
        pairs = list(zip(a, b, strict=False))
        rows.append({"stage": stage, "trials": len(a), "outcomes_differing": sum(x["success"] != y["success"] for x, y in pairs),
                     "final_states_differing": sum(x["final_state"] != y["final_state"] for x, y in pairs)})
    return rows


def cells(results: dict) -> dict[tuple[str, str, str], tuple[int, int]]:
    return {(c["method"], c["table"], c["cell"]): (c["k"], c["n"]) for c in results["cells"]}


def compare_methods(ref: dict, other: dict) -> list[dict]:
    a, b = cells(ref), cells(other)
    rows = []
    for method in sorted({m for m, _, _ in a}):
        mine = [c for c in a if c[0] == method]
        ka, n = sum(a[c][0] for c in mine), sum(a[c][1] for c in mine)
        kb = sum(b.get(c, (0, 0))[0] for c in mine)
        moved = [c for c in mine if b.get(c) != a[c]]
        rows.append({"method": method, "n": n, "k_reference": ka, "k_emulated": kb, "cells": len(mine),
                     "cells_moved": len(moved), "largest_cell_move": max((abs(b.get(c, (0, 0))[0] - a[c][0])
                                                                         for c in mine), default=0)})
    return rows


def markdown(stage_rows: list[dict], method_rows: list[dict], meta: dict, trial_rows: list[dict] = ()) -> str:
    lines = [f"commit {meta['commit'][:10]}, profile {meta['profile']}, setting {meta['setting']} "
             f"({', '.join([f'{k}={v}' for k, v in SETTINGS[meta['setting']].items()] + ARGS[meta['setting']])}), reference: {meta['reference']}; "
             f"emulated study {meta['emulated_s']:.0f} s"
             + (f", reference study {meta['reference_s']:.0f} s" if meta.get("reference_s") else "")
             + f"; load average {meta['load']:.1f}", ""]
    if stage_rows:
        lines += ["| stage | same key | outputs identical | files differing |", "|---|---|---|---|"]
        for r in stage_rows:
            diff = "–" if r["files_differing"] is None else f"{r['files_differing']} of {r['files']}"
            lines.append(f"| {r['stage']} | {'yes' if r['same_key'] else 'NO'} | "
                         f"{'yes' if r['identical'] else 'no'} | {diff} |")
        lines.append("")
    if trial_rows:
        lines += ["| stage | trials | outcomes differing | final states differing (any bit) |", "|---|---|---|---|"]
        lines += [f"| {r['stage']} | {r['trials']} | {r['outcomes_differing']} | {r['final_states_differing']} |"
                  for r in trial_rows]
        lines.append("")
    lines += ["| method | reference k/n | emulated k/n | Δ | cells moved | largest move in a cell |",
              "|---|---|---|---|---|---|"]
    for r in method_rows:
        lines.append(f"| {r['method']} | {r['k_reference']}/{r['n']} | {r['k_emulated']}/{r['n']} | "
                     f"{r['k_emulated'] - r['k_reference']:+d} | {r['cells_moved']} of {r['cells']} | "
                     f"{r['largest_cell_move']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    ap.add_argument("--setting", default="no-avx2", choices=sorted(SETTINGS))
    ap.add_argument("--reference", default="run",
                    help="run: the same clone natively in this session; committed: reports/<profile>/results.json; "
                         "or the path of a project built from an empty store at the same commit")
    ap.add_argument("--keep", type=Path, default=None, help="build the clones under DIR and keep them")
    ap.add_argument("--json", type=Path, default=None, help="also write the comparison here")
    args = ap.parse_args(argv)
    base = args.keep or Path(tempfile.mkdtemp(prefix="palmcast-cpu-spread-"))
    base.mkdir(parents=True, exist_ok=True)
    emulated = base / "emulated"
    commit = clone(emulated)
    meta = {"commit": commit, "profile": args.profile, "setting": args.setting, "reference": args.reference}
    meta["emulated_s"] = run_study(emulated, args.profile, args.jobs, SETTINGS[args.setting], ARGS[args.setting])
    other = json.loads((emulated / "reports" / args.profile / "results.json").read_text())
    stage_rows: list[dict] = []
    trial_rows: list[dict] = []
    if args.reference == "committed":
        ref = json.loads((ROOT / "reports" / args.profile / "results.json").read_text())
    else:  # a project to compare stage by stage: built here natively (run), or given
        if args.reference == "run":
            native = base / "native"
            clone(native)
            meta["reference_s"] = run_study(native, args.profile, args.jobs, {})
        else:
            native = Path(args.reference)
            if not (native / "reports" / args.profile / "results.json").is_file():
                raise SystemExit(f"--reference {native}: no reports/{args.profile}/results.json there (build it first)")
        ref = json.loads((native / "reports" / args.profile / "results.json").read_text())
        stage_rows = compare_stages(stage_outputs(native, args.profile), stage_outputs(emulated, args.profile))
        trial_rows = compare_trials(native, emulated, args.profile)
    meta["load"] = os.getloadavg()[0]
    method_rows = compare_methods(ref, other)
    print(markdown(stage_rows, method_rows, meta, trial_rows))
    if args.json:
        args.json.write_text(json.dumps({"meta": meta, "stages": stage_rows, "trials": trial_rows, "methods": method_rows},
                                        indent=1) + "\n")
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
