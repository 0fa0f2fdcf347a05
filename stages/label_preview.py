"""Stage `label_preview`: contact sheets of clips with their labelled palm track, to check labels by eye.

A side stage (nothing reads it but the report). Inputs: ``clips`` (clip stage: frames),
``labels`` (labels stage: trajectories.npy, valid.npy, hand_boxes.npy, clips.csv).
Output ``preview``: ``labels_<i>.png`` (`palmcast.hands.preview`). Params: ``clips``
(how many clips, default 8), ``per_sheet`` (default 4), ``tile_width`` (px, default 160).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from palmcast.engine import StageContext
from palmcast.hands import LabelError
from palmcast.hands.preview import write_sheets

KEYS = {"clips", "per_sheet", "tile_width"}


def run(ctx: StageContext) -> None:
    extra = set(ctx.params) - KEYS
    if extra:
        raise LabelError(f"stages/label_preview.py: unknown params {sorted(extra)}; valid: {sorted(KEYS)}")
    labels = Path(ctx.inputs["labels"])
    with (labels / "clips.csv").open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    traj = np.load(labels / "trajectories.npy", allow_pickle=False)  # (N, T, 8)
    valid = np.load(labels / "valid.npy", allow_pickle=False)  # (N, T)
    boxes = np.load(labels / "hand_boxes.npy", allow_pickle=False)  # (N, T, 2, 8)
    sheets = write_sheets(rows, Path(ctx.inputs["clips"]), traj, valid, boxes, Path(ctx.outputs["preview"]),
                          int(ctx.params.get("clips", 8)), int(ctx.params.get("per_sheet", 4)),
                          int(ctx.params.get("tile_width", 160)))
    ctx.log_metrics(sheets=len(sheets))
