"""Tokens of each labelled clip's first frame (o_1) and goal (last) frame: the features stage's procedure.

Rows follow labels' ``clips.csv``. A clip whose labels were mirrored (left hands, its
``mirrored`` column) has its frames mirrored before anything else, so that image and labels
agree (labels' hand boxes are already in the mirrored frame). Hands (labels' ``hand_boxes.npy``) are inpainted
before encoding when asked (`palmcast.features.hand_removal`); with ``align_goal`` the
goal frame is warped into the first frame's view (`palmcast.features.goal_alignment`).
A sharded run writes its rows' order (``rows.npy``) so `merge_features` can restore it.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from palmcast.data.clips import frame_paths
from palmcast.features.errors import FeaturesError
from palmcast.features.extract import WORLD_ARCH, Backbone, BackboneConfig, encode_loaded, read_rgb
from palmcast.features.goal_alignment import align_goal
from palmcast.features.hand_removal import remove_hands

STAGE_PARAMS = ("shards", "remove_hands", "hand_pad", "hand_mask", "align_goal", "device", "bf16", "backbone")
# (the rest is BackboneConfig)
HAND_MASKS = ("joints", "box")
BACKBONES = ("world", "imagenet")
WORLD_CHECKPOINT = "backbone.pt"  # the pretrain stage's checkpoint, copied beside backbone.json


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def clip_frames(clips_dir: Path, labels_dir: Path) -> tuple[list[str], list[list[Path]]]:
    """Clip ids in labels' order and the paths of each clip's frames (first = o_1, last = goal)."""
    frames = frame_paths(clips_dir)
    ids = [r["clip_id"] for r in read_csv(labels_dir / "clips.csv")]
    missing = [c for c in ids if c not in frames]
    if missing:
        raise FeaturesError(f"{labels_dir / 'clips.csv'}: clips {missing[:3]} are not in {clips_dir / 'index.csv'}")
    return ids, [frames[c] for c in ids]


def mirrored_rows(labels_dir: Path) -> np.ndarray:
    """(N,) bool: whether labels mirrored each clip (a clips.csv without the column: none)."""
    return np.array([r.get("mirrored", "0") == "1" for r in read_csv(labels_dir / "clips.csv")], bool)


def clip_image(path: Path, mirrored: bool) -> np.ndarray:
    """A clip frame as the features see it: RGB, mirrored left-right when its labels are."""
    img = read_rgb(path)
    return np.ascontiguousarray(img[:, ::-1]) if mirrored else img


def hand_boxes(labels_dir: Path, n: int) -> np.ndarray:
    """labels' (N, T, 2, 8) hands, checked against the clip count and frames per clip."""
    path = labels_dir / "hand_boxes.npy"
    if not path.is_file():
        raise FeaturesError(f"{path}: missing; remove_hands needs the labels stage's hand boxes "
                            "(rerun labels, or set features.remove_hands false)")
    frames = len(np.load(labels_dir / "valid.npy")[0])
    boxes = np.load(path, allow_pickle=False)
    if boxes.ndim != 4 or boxes.shape[0] != n or boxes.shape[2:] != (2, 8) or boxes.shape[1] != frames:
        raise FeaturesError(f"{path}: shape {boxes.shape}, expected ({n}, {frames}, 2, 8)")
    return boxes


def hand_joints(labels_dir: Path, boxes: np.ndarray) -> np.ndarray:
    """labels' (N, T, 2, 21, 2) hand joints, checked against the hand boxes' shape."""
    path = labels_dir / "hand_joints.npy"
    if not path.is_file():
        raise FeaturesError(f"{path}: missing; features.hand_mask: joints needs the labels stage's hand joints "
                            "(rerun labels, or set features.hand_mask: box)")
    joints = np.load(path, allow_pickle=False)
    if joints.shape != (*boxes.shape[:3], 21, 2):
        raise FeaturesError(f"{path}: shape {joints.shape}, expected {(*boxes.shape[:3], 21, 2)}")
    return joints


def backbone_config(params: dict[str, Any], checkpoint_dir: str | Path | None, out: Path) -> BackboneConfig:
    """The BackboneConfig of ``features.backbone``: world copies the pretrain stage's checkpoint into ``out``."""
    kind = params.get("backbone", "imagenet")
    if kind not in BACKBONES:
        raise FeaturesError(f"features.backbone={kind!r}: valid: {', '.join(BACKBONES)}")
    cfg = {k: v for k, v in params.items() if k not in STAGE_PARAMS}
    if kind == "imagenet":
        if checkpoint_dir is not None:
            raise FeaturesError("features.backbone=imagenet: the input 'backbone' must be null (it is the world backbone's)")
        return BackboneConfig.from_dict(cfg)
    if checkpoint_dir is None:
        raise FeaturesError("features.backbone=world: needs the input 'backbone' (pretrain.backbone)")
    src = Path(checkpoint_dir) / WORLD_CHECKPOINT
    if not src.is_file():
        raise FeaturesError(f"{src}: missing; the pretrain stage writes it")
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, out / WORLD_CHECKPOINT)
    return BackboneConfig.from_dict({**cfg, "arch": WORLD_ARCH, "weights": str(out / WORLD_CHECKPOINT)})


def frame_as_encoded(path: Path, mirrored: bool, hands: np.ndarray | None = None, pad: float = 0.25,
                     joints: np.ndarray | None = None) -> np.ndarray:
    """One clip frame as the features stage encodes it: mirrored when its labels are, and with
    ``hands`` (K, 8) removed (tightly around ``joints`` (K, 21, 2) where given)."""
    img = clip_image(path, mirrored)
    return img if hands is None else remove_hands(img, hands, pad, joints=joints)


def encode_clips(backbone: Backbone, frames: list[list[Path]], rows: list[int], hands: np.ndarray | None,
                 pad: float, align: bool, progress: Callable[..., Iterable[Any]],
                 mirrored: np.ndarray | None = None,
                 joints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(first, goal) tokens (n, L, C) of ``rows``, and per row whether its goal was aligned (``align`` only).
    ``mirrored`` (N,) bool: clips whose frames are mirrored first (see :func:`mirrored_rows`);
    ``joints`` (N, T, 2, 21, 2): mask the hands tightly around their joints (else their padded boxes).

    Frames are loaded by `encode_loaded`'s threads: each call writes only its own row.
    """
    aligned = np.zeros(len(rows), bool)  # per row of ``rows``
    flip = np.zeros(len(frames), bool) if mirrored is None else np.asarray(mirrored, bool)

    def clean(img: np.ndarray, i: int, t: int) -> np.ndarray:
        return remove_hands(img, hands[i, t], pad, joints=None if joints is None else joints[i, t])

    def image(i: int, t: int) -> np.ndarray:
        return frame_as_encoded(frames[i][t], bool(flip[i]), None if hands is None else hands[i, t], pad,
                                None if joints is None else joints[i, t])

    def goal_image(j: int) -> np.ndarray:
        i = rows[j]
        if not align:
            return image(i, -1)
        loaded = [clip_image(p, bool(flip[i])) for p in frames[i]]
        last = loaded[-1] if hands is None else clean(loaded[-1], i, len(loaded) - 1)
        warped, aligned[j] = align_goal(loaded, None if hands is None else hands[i], pad, last)
        return warped

    first = encode_loaded(backbone, lambda j: image(rows[j], 0), len(rows), progress)
    goal = encode_loaded(backbone, goal_image, len(rows), progress)
    return first, goal, (aligned if align else None)


def alignment_metrics(flags: np.ndarray | None) -> dict[str, int]:
    """How many goal frames were warped into the first frame's view, and how many kept unwarped."""
    if flags is None:
        return {}
    return {"goals_aligned": int(flags.sum()), "goals_unaligned": int((~flags).sum())}


def write_features(out: Path, ids: list[str], first: np.ndarray, goal: np.ndarray, backbone: dict,
                   aligned: np.ndarray | None, checkpoint: Path | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if checkpoint is not None and checkpoint.parent != out:
        shutil.copyfile(checkpoint, out / WORLD_CHECKPOINT)
    np.save(out / "first.npy", first.astype(np.float16))
    np.save(out / "goal.npy", goal.astype(np.float16))
    if aligned is not None:
        np.save(out / "goal_aligned.npy", aligned.astype(bool))
    with (out / "index.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["clip_id"])
        w.writerows([c] for c in ids)
    (out / "backbone.json").write_text(json.dumps(backbone, indent=2, sort_keys=True) + "\n")


def merge_features(parts: list[Path], out: Path) -> dict[str, Any]:
    """Reassemble the shards' rows into labels' order; returns the stage's metrics."""
    rows = np.concatenate([np.load(p / "rows.npy") for p in parts])
    order = np.argsort(rows, kind="stable")
    first = np.concatenate([np.load(p / "first.npy") for p in parts])[order]
    goal = np.concatenate([np.load(p / "goal.npy") for p in parts])[order]
    ids = [r["clip_id"] for p in parts for r in read_csv(p / "index.csv")]
    ids = [ids[i] for i in order]
    flags = None
    if all((p / "goal_aligned.npy").is_file() for p in parts):
        flags = np.concatenate([np.load(p / "goal_aligned.npy") for p in parts])[order]
    backbone = json.loads((parts[0] / "backbone.json").read_text())
    checkpoint = parts[0] / WORLD_CHECKPOINT
    write_features(out, ids, first, goal, backbone, flags, checkpoint if checkpoint.is_file() else None)
    return {"clips": len(ids), "tokens": int(first.shape[1]), "channels": int(first.shape[2]),
            "pretrained": bool(backbone.get("pretrained")), **alignment_metrics(flags)}
