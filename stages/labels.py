"""Stage `labels`: palm trajectories h_1..h_T for each clip from FrankMocap outputs.

Inputs: ``clips`` (clip stage output), ``hands`` (FrankMocap root:
``<video_id>/mocap/<frame>_prediction_result.pkl``), optional ``truth`` (smoke
world ground truth; adds label errors to quality.json). Output ``labels``:
``trajectories.npy`` float32 (N, T, 8), ``valid.npy`` bool (N, T) (True where the
hand was detected, False where interpolated), ``hand_joints.npy`` float32 (N, T, 2, 21, 2) (each hand's 21 joints, x/W, y/H),
``hand_boxes.npy`` float32 (N, T, 2, 8)
(each frame's right and left hand: FrankMocap crop box [x, y, w, h], wrist [x, y] and
middle knuckle [x, y], normalised by the image size, NaN where not detected), ``clips.csv``, ``quality.json``, ``rejections.csv``. Params: see ``palmcast.hands.LabelConfig``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from palmcast.engine import StageContext
from palmcast.hands import LabelConfig, LabelError, label_clips, quality, read_index
from palmcast.hands.labels import missing_line
from palmcast.hands.truth_errors import truth_errors

REJECTION_COLUMNS = ("reason", "clip_id", "video_id", "detail")


def _write_csv(path: Path, columns: list[str], rows: list[dict[str, str]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def run(ctx: StageContext) -> None:
    """Label every clip of the index; fail only when no clip keeps a trajectory."""
    cfg = LabelConfig.from_params(ctx.params)
    clips_dir = Path(ctx.inputs["clips"])
    rows = read_index(clips_dir / "index.csv")
    labels = label_clips(rows, Path(ctx.inputs["hands"]), clips_dir, cfg, ctx.progress)
    summary = quality(labels, len(rows))
    missing = missing_line(labels)
    if missing:
        print(f"labels: {missing}")  # the stage log
    if not labels.rows:
        first = labels.rejections[0].detail if labels.rejections else "the clip index is empty"
        raise LabelError(f"labels: no clip kept a trajectory ({summary['rejections']}); first: {first}"
                         + (f"; {missing}" if missing else ""))
    trajectories = np.stack(labels.trajectories).astype(np.float32)  # (N, T, 8)
    valid = np.stack(labels.detected)  # (N, T)
    if "truth" in ctx.inputs:
        summary["truth"] = truth_errors(trajectories, valid, labels.rows, Path(ctx.inputs["truth"]))
    out = Path(ctx.outputs["labels"])
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "trajectories.npy", trajectories)
    np.save(out / "valid.npy", valid)
    np.save(out / "hand_boxes.npy", np.stack(labels.boxes).astype(np.float32))  # (N, T, 2, 8)
    np.save(out / "hand_joints.npy", np.stack(labels.joints).astype(np.float32))  # (N, T, 2, 21, 2)
    _write_csv(out / "clips.csv", list(labels.rows[0]), labels.rows)
    rejected = sorted(({"reason": r.reason or "", "clip_id": r.clip_id, "video_id": r.video_id, "detail": r.detail}
                       for r in labels.rejections), key=lambda r: (r["video_id"], r["clip_id"]))
    _write_csv(out / "rejections.csv", list(REJECTION_COLUMNS), rejected)
    (out / "quality.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    ctx.log_metrics(clips=len(labels.rows), rejected=len(labels.rejections),
                    detected_fraction=round(summary["frames_detected_fraction"], 4))
