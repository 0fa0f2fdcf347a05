"""What the localisation chain reads: the human first frames as the features stage hands them over,
and the robot's trial views, each with its part maps, cell centres and labelled contact."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from palmcast.features import Backbone
from palmcast.features.clip_tokens import (
    clip_frames,
    frame_as_encoded,
    hand_boxes,
    hand_joints,
    mirrored_rows,
    read_csv,
)
from palmcast.pretrain.labels import KINDS
from palmcast.probes.chain import HANDLE_KINDS, HANDLE_NOUNS, cell_centres, dense_maps
from palmcast.synth.vocabulary import TASKS
from palmcast.tasks import TASK_OBJECT
from palmcast.trials.views import read_views

# an EPIC noun key -> the object kind it names in this world ("cupboard" -> door, "board:chopping" -> veggies)
NOUN_KIND = {noun: t.kind for t in TASKS for noun in t.all_nouns}


def first_frames(clips: Path, labels: Path, features: dict[str, Any]) -> list[np.ndarray]:
    """Each labelled clip's o_1 as the features stage encodes it (mirrored, hands removed as its params say)."""
    ids, frames = clip_frames(clips, labels)
    flip = mirrored_rows(labels)
    boxes = hand_boxes(labels, len(ids)) if features.get("remove_hands", False) else None
    joints = hand_joints(labels, boxes) if boxes is not None and features.get("hand_mask", "box") == "joints" else None
    pad = float(features.get("hand_pad", 0.25))
    return [frame_as_encoded(frames[i][0], bool(flip[i]), None if boxes is None else boxes[i, 0], pad,
                             None if joints is None else joints[i, 0]) for i in range(len(ids))]


def human_side(clips: Path, labels: Path, backbone: Backbone, features: dict[str, Any], row: int) -> dict[str, np.ndarray]:
    rows = read_csv(labels / "clips.csv")
    traj, valid = np.load(labels / "trajectories.npy"), np.load(labels / "valid.npy")
    keep = valid[:, row - 1] & np.isfinite(traj[:, row - 1, :2]).all(1)
    images = first_frames(clips, labels, features)
    idx = np.flatnonzero(keep)
    # the object the clip acts on, from its noun; a noun this world does not know: the background's id
    kinds = [KINDS.index(NOUN_KIND[rows[i]["noun"]]) if rows[i]["noun"] in NOUN_KIND else 0 for i in idx]
    maps, kind = dense_maps(backbone, [images[i] for i in idx], kinds)
    canvas = tuple(backbone.config.input_size)
    centres = np.stack([cell_centres(canvas, maps.shape[2:], (int(rows[i]["width"]), int(rows[i]["height"])))
                        for i in idx])
    return {"maps": maps, "kind": kind, "centres": centres, "contacts": traj[idx, row - 1, :2].astype(np.float64),
            "handle": np.array([rows[i]["noun"] in HANDLE_NOUNS for i in idx]),
            "train": np.array([rows[i]["split"] == "train" for i in idx])}


def robot_side(views: Path, backbone: Backbone) -> dict[str, np.ndarray]:
    rows, images, contacts = read_views(views)
    maps, kind = dense_maps(backbone, images, [KINDS.index(TASK_OBJECT[r["task"]]) for r in rows])
    canvas = tuple(backbone.config.input_size)
    centres = np.stack([cell_centres(canvas, maps.shape[2:], (im.shape[1], im.shape[0])) for im in images])
    return {"maps": maps, "kind": kind, "centres": centres, "contacts": contacts,
            "handle": np.array([TASK_OBJECT[r["task"]] in HANDLE_KINDS for r in rows])}
