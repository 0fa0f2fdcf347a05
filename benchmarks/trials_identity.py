"""Check: rerun a trials stage from a built store's inputs with this checkout's code; compare its bytes.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/trials_identity.py --methods oracle,uncond
[--store artifacts/latest/smoke] [--per-cell N] [--reference] [--out DIR]``.

For each method it reads the stage's params from ``trials[<method>]/manifest.json`` of
the store, binds the same inputs the pipeline binds (``calibrate``, ``labels``,
``features``, ``train[<variant>]``), runs the whole plan (or its first ``--per-cell``
trials of each cell) in one process as a shard does (`palmcast.trials.outputs.run_shard`,
in `shard_order`), and compares ``trials.csv`` with the store's byte for byte (a
``--per-cell`` run: its rows against the store's rows of the same trials), then every
example PNG and clip GIF it wrote. ``--reference`` runs the former code path
(`palmcast.trials.reference`). Prints CPU seconds per trial. Exit status 1 on a difference.
``--compare N`` instead runs N unrecorded trials of each method both ways, alternating
trial by trial with the store's own trained policies, and prints the CPU before/after.
One process, one core (as a shard runs).
"""

from __future__ import annotations

import argparse
import contextlib
import filecmp
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from palmcast.trials.design import ABLATIONS, MODEL_METHODS, policy_of  # noqa: E402
from palmcast.trials.outputs import run_shard  # noqa: E402
from palmcast.trials.results import merge_csvs, read_csv, write_csv  # noqa: E402
from palmcast.trials.runner import TrialsConfig, shard_order  # noqa: E402


def stage_inputs(store: Path, method: str) -> dict[str, Path]:
    """The inputs pipeline.yaml binds to ``trials[method]``, from the store's ``latest`` links."""
    inputs = {"calibration": store / "calibrate" / "calibration", "labels": store / "labels" / "labels",
              "features": store / "features" / "features"}
    if policy_of(method) in MODEL_METHODS:
        inputs["model"] = store / f"train[{ABLATIONS.get(method, method)}]" / "model"
    return inputs


def check(store: Path, method: str, per_cell: int | None, out: Path) -> tuple[bool, int, float]:
    """Run and compare one method; returns (identical, trials, CPU seconds)."""
    stage = store / f"trials[{method}]"
    params = dict(json.loads((stage / "manifest.json").read_text())["components"]["params"])
    params.pop("method", None)
    cfg = TrialsConfig.from_params(params)
    specs = cfg.specs(method)
    if per_cell is not None:
        specs = [s for s in specs if s.index < per_cell]
    c0 = time.process_time()
    run_shard(method, stage_inputs(store, method), cfg, shard_order(specs, cfg.clips), out, lambda it: it)
    cpu = time.process_time() - c0
    ok = True
    want, merged = stage / "trials" / "trials.csv", out / "merged.csv"
    merge_csvs([out / "trials.csv"], merged)  # sorted, as the stage's merge writes it
    if per_cell is None:
        same = filecmp.cmp(want, merged, shallow=False)
    else:  # the store's rows of these trials, written the same way
        keys = {(s.cell.table, s.cell.name, str(s.index)) for s in specs}
        write_csv(out / "store_rows.csv", [r for r in read_csv(want) if (r["table"], r["cell"], r["index"]) in keys])
        same = filecmp.cmp(out / "store_rows.csv", merged, shallow=False)
    print(f"  {method}: trials.csv ({len(specs)} trials) {'identical' if same else 'DIFFERS'}")
    ok &= same
    for sub in ("examples", "clips"):
        for f in sorted((out / sub).glob("*")) if (out / sub).is_dir() else []:
            ref = stage / "trials" / sub / f.name
            if not filecmp.cmp(ref, f, shallow=False):
                print(f"  {method}: {sub}/{f.name} DIFFERS")
                ok = False
        n = len(list((out / sub).glob("*"))) if (out / sub).is_dir() else 0
        if per_cell is None:  # the whole plan: the same set of files as the store's
            names = {f.name for f in (out / sub).glob("*")} if (out / sub).is_dir() else set()
            store = {f.name for f in (stage / "trials" / sub).glob("*")} if (stage / "trials" / sub).is_dir() else set()
            if names != store:
                print(f"  {method}: {sub} differ in name: {sorted(names ^ store)}")
                ok = False
        print(f"  {method}: {n} {sub} compared")
    return ok, len(specs), cpu


def compare(store: Path, method: str, n: int) -> tuple[float, float]:
    """Mean CPU-s per trial on the former and the current path: ``n`` unrecorded trials spread
    over the method's cells, with the store's own policy, alternating trial by trial."""
    from palmcast.deploy.inverse_projection import CameraCalibration
    from palmcast.trials.outputs import build_policy, limit_threads
    from palmcast.trials.reference import reference_path
    from palmcast.trials.runner import run_trials

    params = dict(json.loads((store / f"trials[{method}]" / "manifest.json").read_text())["components"]["params"])
    params.pop("method", None)
    cfg = TrialsConfig.from_params(params)
    inputs = stage_inputs(store, method)
    limit_threads(cfg.threads, method)
    calib = CameraCalibration.from_json(inputs["calibration"] / "calibration.json")
    policy = build_policy(inputs, method, cfg)
    specs = [s for s in cfg.specs(method) if s.index >= cfg.clips]
    specs = specs[:: max(1, len(specs) // n)][:n]
    run_trials(method, specs[:1], policy, calib, cfg)  # one-off: this kind's compile and renderer
    cpu: dict[bool, list[float]] = {False: [], True: []}
    for spec in specs:
        rows = []
        for ref in (True, False):
            with reference_path() if ref else contextlib.nullcontext():
                r, t = run_trials(method, [spec], policy, calib, cfg)
            rows.append(r[0].row())
            cpu[ref].append(t[0][1])
        if rows[0] != rows[1]:
            raise SystemExit(f"{method}: {spec.cell.key}#{spec.index} differs between the two paths")
    return sum(cpu[True]) / len(specs), sum(cpu[False]) / len(specs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, default=Path("artifacts/latest/smoke"))
    ap.add_argument("--methods", default="oracle,uncond")
    ap.add_argument("--per-cell", type=int, default=None, help="only the first N trials of each cell")
    ap.add_argument("--reference", action="store_true", help="run the former code path")
    ap.add_argument("--out", type=Path, default=None, help="keep the outputs here (default: a temporary folder)")
    ap.add_argument("--compare", type=int, default=0, metavar="N",
                    help="instead: N unrecorded trials per method on both paths, rows compared, CPU before/after")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from palmcast.trials.reference import reference_path

    if args.compare:
        for m in args.methods.split(","):
            before, after = compare(args.store, m, args.compare)
            print(f"  {m}: {args.compare} trials, rows identical; mean CPU per trial {before:.3f} s before, "
                  f"{after:.3f} s after, {before / after:.2f}x; load {os.getloadavg()[0]:.1f}")
        return
    root = args.out or Path(tempfile.mkdtemp(prefix="trials-identity-"))
    print(f"store {args.store.resolve()}; code path: {'reference' if args.reference else 'current'}; outputs {root}")
    bad = []
    for m in args.methods.split(","):
        out = root / m
        with reference_path() if args.reference else contextlib.nullcontext():
            ok, n, cpu = check(args.store, m, args.per_cell, out)
        print(f"  {m}: {cpu:.1f} CPU-s, {cpu / max(n, 1):.3f} CPU-s per trial; load {os.getloadavg()[0]:.1f}")
        if not ok:
            bad.append(m)
    print("all identical" if not bad else f"DIFFERENT: {', '.join(bad)}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
