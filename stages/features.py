"""Stage `features`: frozen image tokens of each labelled clip's first frame and goal (last) frame.

Inputs: ``clips`` (frames), ``labels`` (its ``clips.csv`` fixes the row order; its
``hand_boxes.npy`` gives the hands that ``remove_hands`` inpaints before encoding).
Output ``features``: ``first.npy`` / ``goal.npy`` float16 (N, L, C), ``index.csv``
(clip_id, in labels' order), ``backbone.json``, and with ``align_goal``
``goal_aligned.npy`` bool (N,) (False: the clip's homography chain broke and its goal
frame was encoded unwarped). Params: ``palmcast.features.BackboneConfig``
(arch, weights: packaged | none | path, input_size [H, W], grid, seed, batch_size),
plus ``remove_hands`` (bool: inpaint each frame's detected hands first, see
`palmcast.features.hand_removal`), ``hand_pad`` (box padding, fraction of its size),
``align_goal`` (bool: warp the goal frame into the first frame's view through the clip's
ego-motion, see `palmcast.features.goal_alignment`) and ``shards`` (read by the engine).
Sharded: each shard encodes a round-robin slice of the rows; ``merge`` restores the order.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from palmcast.data.clips import frame_paths
from palmcast.engine import StageContext
from palmcast.features import BackboneConfig, FeaturesError, encode_loaded, load_backbone, read_rgb
from palmcast.features.goal_alignment import align_goal
from palmcast.features.hand_removal import remove_hands

STAGE_PARAMS = ("shards", "remove_hands", "hand_pad", "align_goal")  # the rest is BackboneConfig


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _frame_paths(clips_dir: Path, labels_dir: Path) -> tuple[list[str], list[list[Path]]]:
    """Clip ids in labels' order and the paths of each clip's frames (first = o_1, last = goal)."""
    frames = frame_paths(clips_dir)
    ids = [r["clip_id"] for r in _read_csv(labels_dir / "clips.csv")]
    missing = [c for c in ids if c not in frames]
    if missing:
        raise FeaturesError(f"{labels_dir / 'clips.csv'}: clips {missing[:3]} are not in {clips_dir / 'index.csv'}")
    return ids, [frames[c] for c in ids]


def _config(ctx: StageContext) -> BackboneConfig:
    params = {k: v for k, v in ctx.params.items() if k not in STAGE_PARAMS}
    return BackboneConfig.from_dict(params)


def _hand_boxes(labels_dir: Path, n: int, frames: int) -> np.ndarray:
    """labels' (N, T, 2, 8) hands, checked against the clip count and frames per clip."""
    path = labels_dir / "hand_boxes.npy"
    if not path.is_file():
        raise FeaturesError(f"{path}: missing; remove_hands needs the labels stage's hand boxes "
                            "(rerun labels, or set features.remove_hands false)")
    boxes = np.load(path, allow_pickle=False)
    if boxes.ndim != 4 or boxes.shape[0] != n or boxes.shape[2:] != (2, 8) or boxes.shape[1] != frames:
        raise FeaturesError(f"{path}: shape {boxes.shape}, expected ({n}, {frames}, 2, 8)")
    return boxes


def run(ctx: StageContext) -> None:
    """Encode this shard's rows (all rows when unsharded)."""
    ids, clip_frames = _frame_paths(Path(ctx.inputs["clips"]), Path(ctx.inputs["labels"]))
    rows = list(range(len(ids)))
    if ctx.shard is not None:
        rows = ctx.shard.take(rows)
    backbone = load_backbone(_config(ctx))
    labels_dir = Path(ctx.inputs["labels"])
    hands = None  # (N, T, 2, 8)
    if ctx.params.get("remove_hands", False):
        hands = _hand_boxes(labels_dir, len(ids), len(np.load(labels_dir / "valid.npy")[0]))
    pad = float(ctx.params.get("hand_pad", 0.25))
    aligned: list[bool] = []  # per row, in encoding order (align_goal only)

    def image(i: int, t: int) -> np.ndarray:
        img = read_rgb(clip_frames[i][t])
        return img if hands is None else remove_hands(img, hands[i, t], pad)

    def goal_image(i: int) -> np.ndarray:
        if not ctx.params.get("align_goal", False):
            return image(i, -1)
        frames = [read_rgb(p) for p in clip_frames[i]]
        last = frames[-1] if hands is None else remove_hands(frames[-1], hands[i, -1], pad)
        warped, ok = align_goal(frames, None if hands is None else hands[i], pad, last)
        aligned.append(ok)
        return warped

    first = encode_loaded(backbone, lambda j: image(rows[j], 0), len(rows), ctx.progress)  # (n, L, C)
    goal = encode_loaded(backbone, lambda j: goal_image(rows[j]), len(rows), ctx.progress)
    out = Path(ctx.outputs["features"])
    out.mkdir(parents=True, exist_ok=True)
    if ctx.shard is not None:
        np.save(out / "rows.npy", np.asarray(rows, np.int64))
    flags = np.asarray(aligned, bool) if ctx.params.get("align_goal", False) else None
    _write(out, ids if ctx.shard is None else [ids[i] for i in rows], first, goal, backbone.describe(first.shape[1]), flags)
    ctx.log_metrics(clips=len(rows), tokens=int(first.shape[1]), channels=int(first.shape[2]),
                    pretrained=backbone.pretrained, **_alignment_metrics(flags))


def merge(ctx: StageContext) -> None:
    """Reassemble the shards' rows into labels' order."""
    parts = [Path(s["features"]) for s in ctx.shard_outputs]
    rows = np.concatenate([np.load(p / "rows.npy") for p in parts])
    order = np.argsort(rows, kind="stable")
    first = np.concatenate([np.load(p / "first.npy") for p in parts])[order]
    goal = np.concatenate([np.load(p / "goal.npy") for p in parts])[order]
    ids = [r["clip_id"] for p in parts for r in _read_csv(p / "index.csv")]
    ids = [ids[i] for i in order]
    flags = None
    if all((p / "goal_aligned.npy").is_file() for p in parts):
        flags = np.concatenate([np.load(p / "goal_aligned.npy") for p in parts])[order]
    out = Path(ctx.outputs["features"])
    out.mkdir(parents=True, exist_ok=True)
    backbone = json.loads((parts[0] / "backbone.json").read_text())
    _write(out, ids, first, goal, backbone, flags)
    ctx.log_metrics(clips=len(ids), tokens=int(first.shape[1]), channels=int(first.shape[2]),
                    pretrained=bool(backbone.get("pretrained")), **_alignment_metrics(flags))


def _alignment_metrics(flags: np.ndarray | None) -> dict[str, int]:
    """How many goal frames were warped into the first frame's view, and how many kept unwarped."""
    if flags is None:
        return {}
    return {"goals_aligned": int(flags.sum()), "goals_unaligned": int((~flags).sum())}


def _write(out: Path, ids: list[str], first: np.ndarray, goal: np.ndarray, backbone: dict,
           aligned: np.ndarray | None) -> None:
    np.save(out / "first.npy", first.astype(np.float16))
    np.save(out / "goal.npy", goal.astype(np.float16))
    if aligned is not None:
        np.save(out / "goal_aligned.npy", aligned.astype(bool))
    with (out / "index.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["clip_id"])
        w.writerows([c] for c in ids)
    (out / "backbone.json").write_text(json.dumps(backbone, indent=2, sort_keys=True) + "\n")
