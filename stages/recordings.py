"""Stage `recordings[method]`: rerun recordings of a few of a method's trials, by replaying them.

A side output: the trials stage never records, so asking for recordings neither
re-simulates the trials nor changes their key. Each chosen trial (the first trial,
index ``index``, of each cell in ``recordings.cells`` that the method's plan holds)
is replayed with the trials' own params, seed and policy while a recorder watches
(`palmcast.trials.recording`); the replayed result must equal the trial's row in
``trials.csv``, or the stage fails naming the difference.

Params: ``[trials, recordings]``: the trials' params (`TrialsConfig`) and
``recordings``: ``cells`` (cell keys such as ``table1/drawer``), ``index`` (default 0),
``camera_every`` (control steps between camera frames, default 2).
Inputs: the trials stage's (``calibration``; ``model``, ``features`` for the model
variants; ``labels`` for ``random``) and ``trials`` (its output, for the check).
Output ``recordings``: ``<method>_<table>_<cell>_<index>.rrd`` and ``index.json``
(file, trial, result per recording).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
from pathlib import Path  # noqa: E402

from palmcast.deploy.inverse_projection import CameraCalibration  # noqa: E402
from palmcast.engine import StageContext  # noqa: E402
from palmcast.trials.design import check_method  # noqa: E402
from palmcast.trials.errors import TrialsError  # noqa: E402
from palmcast.trials.recording import record_trial  # noqa: E402
from palmcast.trials.results import read_csv  # noqa: E402
from palmcast.trials.runner import TrialsConfig, run_trial  # noqa: E402
from stages import trials as trials_stage  # noqa: E402

KEYS = {"cells", "index", "camera_every"}


def chosen(cfg: TrialsConfig, method: str, cells: list[str], index: int) -> list:
    """The specs to record: trial ``index`` of each of ``cells`` that ``method``'s plan holds."""
    specs = cfg.specs(method)
    # a cell only other methods have (a Table 2 cell for uncond) is simply not this method's
    picked = [s for s in specs if s.cell.key in cells and s.index == index]
    if not picked:
        have = sorted({s.cell.key for s in specs})
        raise TrialsError(f"stages/recordings.py: recordings[{method}]: none of the cells {cells} with index {index} "
                          f"is in the method's plan (its cells: {', '.join(have)})")
    return picked


def run(ctx: StageContext) -> None:
    method = check_method(str(ctx.variant))
    opts = dict(ctx.params.get("recordings") or {})
    extra = set(opts) - KEYS
    if extra:
        raise TrialsError(f"stages/recordings.py: recordings params: unknown {sorted(extra)}; valid: {sorted(KEYS)}")
    cells = [str(c) for c in opts.get("cells") or []]
    if not cells:
        raise TrialsError("stages/recordings.py: recordings.cells is empty; name cells such as [table1/drawer]")
    index, camera_every = int(opts.get("index", 0)), int(opts.get("camera_every", 2))
    cfg = TrialsConfig.from_params({k: v for k, v in (ctx.params.get("trials") or {}).items() if k != "method"})
    trials_stage._limit_threads(cfg.threads)
    calib = CameraCalibration.from_json(trials_stage._file(trials_stage._input(ctx, "calibration", method), "calibration.json"))
    policy = trials_stage.build_policy(ctx, method, cfg)
    rows = {(r["table"], r["cell"], r["index"]): r
            for r in read_csv(Path(trials_stage._input(ctx, "trials", method)) / "trials.csv")}
    out = Path(ctx.outputs["recordings"])
    out.mkdir(parents=True)
    index_rows = []
    for spec in ctx.progress(chosen(cfg, method, cells, index), desc="recordings"):
        name = f"{method}_{spec.cell.table}_{spec.cell.name}_{spec.index}.rrd"
        rec = record_trial(out / name, lambda watch, s=spec: run_trial(method, s, policy, calib, cfg, watch=watch),
                           recording_id=f"{method}/{spec.cell.key}/{spec.index}", camera_every=camera_every)
        row = rec.result.row()
        want = rows.get((spec.cell.table, spec.cell.name, str(spec.index)))
        if want is None:
            raise TrialsError(f"stages/recordings.py: trials.csv of trials[{method}] has no trial {spec.cell.key}#{spec.index}")
        diff = {k: (want[k], row[k]) for k in row if want.get(k) != row[k]}
        if diff:
            raise TrialsError(f"stages/recordings.py: the replay of {method} {spec.cell.key}#{spec.index} differs from "
                              f"trials.csv: {diff}; the trials are not reproducible (or were run with other params)")
        index_rows.append({"file": name, **row})
    (out / "index.json").write_text(json.dumps(index_rows, indent=1, sort_keys=True) + "\n")
    ctx.log_metrics(recordings=len(index_rows))
