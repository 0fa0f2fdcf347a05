"""Rerun recordings of chosen trials, made by replaying them (the ``recordings`` stage's procedure).

A side output: the trials stage never records, so asking for recordings neither
re-simulates the trials nor changes their key. Each chosen trial (trial ``index`` of
each cell in ``cells`` that the method's plan holds) is replayed with the trials' own
params, seed and policy while a recorder watches (`palmcast.trials.recording`); the
replayed result must equal the trial's row in ``trials.csv``, or the replay fails
naming the difference.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.trials.errors import TrialsError
from palmcast.trials.outputs import build_policy, limit_threads, required_input
from palmcast.trials.recording import record_trial
from palmcast.trials.results import read_csv
from palmcast.trials.runner import TrialsConfig, run_trial

KEYS = ("cells", "index", "camera_every")


def chosen(cfg: TrialsConfig, method: str, cells: list[str], index: int) -> list:
    """The specs to record: trial ``index`` of each of ``cells`` that ``method``'s plan holds."""
    specs = cfg.specs(method)
    # a cell only other methods have (a Table 2 cell for uncond) is simply not this method's
    picked = [s for s in specs if s.cell.key in cells and s.index == index]
    if not picked:
        have = sorted({s.cell.key for s in specs})
        raise TrialsError(f"recordings.cells: recordings[{method}]: none of {cells} with index {index} "
                          f"is in the method's plan (its cells: {', '.join(have)})")
    return picked


def record_trials(method: str, inputs: Mapping[str, Path], trials_params: Mapping[str, Any],
                  opts: Mapping[str, Any], out: Path,
                  progress: Callable[[Iterable[Any]], Iterable[Any]] = lambda it: it) -> int:
    """Replay and record the chosen trials into ``out``; returns how many were recorded."""
    extra = sorted(set(opts) - set(KEYS))
    if extra:
        raise TrialsError(f"recordings.{extra[0]}: unknown parameter; valid: {', '.join(KEYS)}")
    cells = [str(c) for c in opts.get("cells") or []]
    if not cells:
        raise TrialsError("recordings.cells: empty; name cells such as [table1/drawer]")
    index, camera_every = int(opts.get("index", 0)), int(opts.get("camera_every", 2))
    cfg = TrialsConfig.from_params({k: v for k, v in trials_params.items() if k != "method"})
    # The trials' GIF clips are the trials stage's; a replay would render a clip frame at every
    # control step only to drop it (half of a recording's renders). Frames only read the
    # simulation, so the replayed result is the same without them.
    cfg = dataclasses.replace(cfg, clips=0)
    limit_threads(cfg.threads, method)
    calib_path = required_input(inputs, "calibration", method)
    calib = CameraCalibration.from_json(calib_path / "calibration.json" if calib_path.is_dir() else calib_path)
    policy = build_policy(inputs, method, cfg)
    rows = {(r["table"], r["cell"], r["index"]): r
            for r in read_csv(required_input(inputs, "trials", method) / "trials.csv")}
    out.mkdir(parents=True)
    index_rows = []
    for spec in progress(chosen(cfg, method, cells, index)):
        name = f"{method}_{spec.cell.table}_{spec.cell.name}_{spec.index}.rrd"
        rec = record_trial(out / name, lambda watch, s=spec: run_trial(method, s, policy, calib, cfg, watch=watch),
                           recording_id=f"{method}/{spec.cell.key}/{spec.index}", camera_every=camera_every)
        row = rec.result.row()
        want = rows.get((spec.cell.table, spec.cell.name, str(spec.index)))
        if want is None:
            raise TrialsError(f"recordings[{method}]: trials.csv of trials[{method}] has no trial {spec.cell.key}#{spec.index}")
        diff = {k: (want[k], row[k]) for k in row if want.get(k) != row[k]}
        if diff:
            raise TrialsError(f"recordings[{method}]: the replay of {spec.cell.key}#{spec.index} differs from "
                              f"trials.csv: {diff}; the trials are not reproducible (or were run with other params)")
        index_rows.append({"file": name, **row})
    (out / "index.json").write_text(json.dumps(index_rows, indent=1, sort_keys=True) + "\n")
    return len(index_rows)
