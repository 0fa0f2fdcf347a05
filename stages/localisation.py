"""Stage `localisation`: the gate before a trained policy is trusted (palmcast.probes.localisation).

Inputs: ``features`` (first.npy, backbone.json), ``labels`` (trajectories.npy, valid.npy),
``robot_views`` (the trials' initial images and the oracle's contact pixel, stage ``robot_views``).
A ridge regression on the human clips' frozen first-frame tokens is fitted to the labelled
contact h_row and scored on the robot views against the oracle's contact pixel. Output ``gate``:
``gate.json`` (errors, constants, ``passed``), ``gate.md``.
Params: ``palmcast.probes.localisation.GateParams`` (``threads``: torch, OpenCV and OpenBLAS
threads, pinned so the gate's bytes do not depend on the worker). A failed gate is recorded, not raised:
the study still runs, and the report says the policies' localisation is not to be trusted.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from palmcast.engine import StageContext
from palmcast.features import encode_images, load_backbone
from palmcast.probes.localisation import GateError, GateParams, gate, markdown
from palmcast.runtime.threads import pin_threads
from palmcast.trials.views import read_views


def run(ctx: StageContext) -> None:
    p = GateParams.from_params(dict(ctx.params))
    pin_threads(p.threads)  # the same bytes locally (all cores) and in a Ray task (its reserved CPUs)
    features, labels = Path(ctx.inputs["features"]), Path(ctx.inputs["labels"])
    first = np.load(features / "first.npy")
    traj, valid = np.load(labels / "trajectories.npy"), np.load(labels / "valid.npy")
    if len(first) != len(traj):
        raise GateError(f"{features / 'first.npy'}: {len(first)} rows, labels have {len(traj)}")
    if not 1 <= p.row <= traj.shape[1]:
        raise GateError(f"localisation.row={p.row}: the labels have rows 1..{traj.shape[1]}")
    keep = valid[:, p.row - 1] & np.isfinite(traj[:, p.row - 1, :2]).all(1)
    _, images, contacts = read_views(Path(ctx.inputs["robot_views"]))
    robot = encode_images(load_backbone(features / "backbone.json"), images)
    rec = gate(first[keep], traj[keep, p.row - 1, :2].astype(np.float64), robot, contacts, p.min_gain)
    rec["row"] = p.row
    out = Path(ctx.outputs["gate"])
    out.mkdir(parents=True, exist_ok=True)
    (out / "gate.json").write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    (out / "gate.md").write_text(markdown(rec))
    if not rec["passed"]:
        ctx.log.info(f"localisation gate FAILS: {rec['robot_contact_error']:.3f} vs constant "
                     f"{rec['constant_robot_mean_error']:.3f}")
    ctx.log_metrics(passed=rec["passed"], robot_contact_error=round(rec["robot_contact_error"], 4),
                    constant=round(rec["constant_robot_mean_error"], 4),
                    robot_trained=round(rec["robot_trained_cv_error"], 4))
