"""Forecasts scored in the robot's own view: where does the model put the contact on a trial's image?

The robot views (`palmcast.trials.views`: the trials' initial images, and goal images
in goal cells, with the oracle's contact) are encoded with the features backbone
exactly as a trial's policy encodes them. Per view, the forecast's contact row
``h_c`` (``contact_row``; 3 in the smoke world, whose 2 s clips start at the ready
pose, two rows before contact) is compared with the oracle's grasp:

- ``contact_error``: mean over the K prior samples of |(x, y) − oracle| in x/W, y/H
  (``contact_error_best``: best of K);
- ``rotation_error_deg``: mean over K of the angle between the forecast's contact
  rotation and the oracle's;
- the same for a ``constant`` (the training labels' mean contact: knows nothing of
  the image) and ``nearest_neighbours`` (the K training clips nearest in feature space).

Whether the frozen tokens can localise at all is the localisation gate's question
(`palmcast.probes.localisation`); this module scores what the trained model does.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from palmcast.features import encode_images, read_rgb
from palmcast.forecast import evaluate as ev
from palmcast.geometry import angle_deg, exp_so3, log_so3, project_to_so3


@dataclass(frozen=True)
class RobotViews:
    """The views of one table: tokens of the initial (and goal) images and the oracle's contact."""

    first: np.ndarray  # (n, L, C)
    goal: np.ndarray | None  # (n, L, C) or None
    contact_xy: np.ndarray  # (n, 2)
    contact_rot: np.ndarray  # (n, 3) camera-frame rotation vectors


def load_views(views_dir: Path, table: str, backbone, with_goal: bool) -> RobotViews | None:
    """The ``table``'s views, encoded; None when there are none."""
    path = views_dir / "views.csv"
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = [r for r in csv.DictReader(f) if r["table"] == table]
    except (OSError, KeyError) as exc:
        raise ev.EvaluationError(f"{path}: cannot read the robot views ({exc})") from None
    if not rows:
        return None
    first = encode_images(backbone, [read_rgb(views_dir / r["image"]) for r in rows])
    goal = encode_images(backbone, [read_rgb(views_dir / r["goal_image"]) for r in rows]) if with_goal else None
    xy = np.array([[float(r["contact_x"]), float(r["contact_y"])] for r in rows])
    rot = np.array([[float(r[f"contact_r{a}"]) for a in "xyz"] for r in rows])
    return RobotViews(first, goal, xy, rot)


def contact_scores(samples: np.ndarray, views: RobotViews, row: int) -> dict[str, float]:
    """Errors of samples (n, K, T, 8) at the contact row against the oracle's contact."""
    c = samples[:, :, row]  # (n, K, 8)
    d = np.linalg.norm(c[..., :2] - views.contact_xy[:, None], axis=-1)  # (n, K)
    rot = angle_deg(exp_so3(c[..., 5:8]), exp_so3(views.contact_rot)[:, None])  # (n, K)
    return {"contact_error": float(d.mean()), "contact_error_best": float(d.min(1).mean()),
            "rotation_error_deg": float(rot.mean()), "views": int(len(d))}


def robot_view_metrics(model, study, train_rows: np.ndarray, views: RobotViews, row: int,
                       k: int, seed: int) -> dict[str, Any]:
    """Model, constant and nearest neighbours at the contact row (``train_rows``: the clips the model
    was trained on)."""
    goal = views.goal if model.cfg.goal else None
    samples = model.sample_batch(views.first, goal, k, seed)  # (n, K, T, 8)
    traj, valid = study.traj[train_rows], study.valid[train_rows]
    labelled = valid[:, row]
    if labelled.sum() < 2:
        raise ev.EvaluationError(f"evaluate.contact_row: {row + 1}: fewer than 2 training clips have h_{row + 1} labelled")
    contact = traj[labelled, row]  # (M, 8)
    constant = np.zeros((len(views.first), 1, traj.shape[1], 8))
    constant[:, :, row, :2] = contact[:, :2].mean(0)  # knows nothing of the image
    constant[:, :, row, 5:8] = log_so3(project_to_so3(exp_so3(contact[:, 5:8]).mean(0)))  # chordal mean rotation
    desc_tr = ev.descriptor(study.first[train_rows], study.goal[train_rows] if model.cfg.goal else None)
    nn = ev.nearest_neighbours(desc_tr, traj, valid, ev.descriptor(views.first, goal), k)
    return {
        "contact_row": row + 1,
        "model": contact_scores(samples, views, row),
        "constant": contact_scores(constant, views, row),
        "nearest_neighbours": contact_scores(nn, views, row),
    }


def robot_view_markdown(m: dict[str, Any]) -> str:
    """The section evaluate's metrics.md gets."""
    lines = [f"### The contact in the robot's view (h_{m['contact_row']} on {m['model']['views']} trial images)\n",
             "| method | contact error (mean of K) | best of K | rotation error at contact (°) |",
             "|---|---|---|---|"]
    for name in ("model", "constant", "nearest_neighbours"):
        s = m[name]
        lines.append(f"| {name} | {s['contact_error']:.4f} | {s['contact_error_best']:.4f} | "
                     f"{s['rotation_error_deg']:.1f} |")
    return "\n".join(lines) + "\n"
