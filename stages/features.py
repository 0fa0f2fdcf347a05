"""Stage `features`: frozen image tokens of each labelled clip's first frame and goal (last) frame.

Inputs: ``clips`` (frames), ``labels`` (its ``clips.csv`` fixes the row order; its
``hand_boxes.npy`` gives the hands that ``remove_hands`` inpaints before encoding).
Output ``features``: ``first.npy`` / ``goal.npy`` float16 (N, L, C), ``index.csv``
(clip_id, in labels' order), ``backbone.json``. Params: ``palmcast.features.BackboneConfig``
(arch, weights: packaged | none | path, input_size [H, W], grid, seed, batch_size),
plus ``remove_hands`` (bool: inpaint each frame's detected hands first, see
`palmcast.features.hand_removal`), ``hand_pad`` (box padding, fraction of its size) and
``shards`` (read by the engine).
Sharded: each shard encodes a round-robin slice of the rows; ``merge`` restores the order.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from palmcast.clips import frame_paths
from palmcast.engine import StageContext
from palmcast.features import BackboneConfig, FeaturesError, encode_images, load_backbone, read_rgb
from palmcast.features.hand_removal import remove_hands

STAGE_PARAMS = ("shards", "remove_hands", "hand_pad")  # the rest is BackboneConfig


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _frame_paths(clips_dir: Path, labels_dir: Path) -> tuple[list[str], list[Path], list[Path]]:
    """Clip ids in labels' order and the paths of their first and last frames."""
    frames = frame_paths(clips_dir)
    ids = [r["clip_id"] for r in _read_csv(labels_dir / "clips.csv")]
    missing = [c for c in ids if c not in frames]
    if missing:
        raise FeaturesError(f"{labels_dir / 'clips.csv'}: clips {missing[:3]} are not in {clips_dir / 'index.csv'}")
    return ids, [frames[c][0] for c in ids], [frames[c][-1] for c in ids]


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


def _encode(backbone, paths: list[Path], boxes: np.ndarray | None, pad: float, progress) -> np.ndarray:
    """Encode frames batch by batch, each with its hands inpainted when ``boxes`` (n, 2, 8) is given."""
    bs = backbone.config.batch_size
    starts = range(0, len(paths), bs)
    chunks = []
    for s in progress(starts, len(starts), "features"):
        imgs = [read_rgb(p) for p in paths[s : s + bs]]
        if boxes is not None:
            imgs = [remove_hands(im, b, pad) for im, b in zip(imgs, boxes[s : s + bs], strict=True)]
        chunks.append(encode_images(backbone, imgs))
    if not chunks:
        raise FeaturesError("no images to encode")
    return np.concatenate(chunks, 0)


def run(ctx: StageContext) -> None:
    """Encode this shard's rows (all rows when unsharded)."""
    ids, first_paths, goal_paths = _frame_paths(Path(ctx.inputs["clips"]), Path(ctx.inputs["labels"]))
    rows = list(range(len(ids)))
    if ctx.shard is not None:
        rows = ctx.shard.take(rows)
    backbone = load_backbone(_config(ctx))
    first_boxes = goal_boxes = None
    if ctx.params.get("remove_hands", False):
        labels_dir = Path(ctx.inputs["labels"])
        boxes = _hand_boxes(labels_dir, len(ids), len(np.load(labels_dir / "valid.npy")[0]))
        first_boxes, goal_boxes = boxes[rows, 0], boxes[rows, -1]  # (n, 2, 8): o_1's and o_T's hands
    pad = float(ctx.params.get("hand_pad", 0.25))
    first = _encode(backbone, [first_paths[i] for i in rows], first_boxes, pad, ctx.progress)  # (n, L, C)
    goal = _encode(backbone, [goal_paths[i] for i in rows], goal_boxes, pad, ctx.progress)
    out = Path(ctx.outputs["features"])
    out.mkdir(parents=True, exist_ok=True)
    if ctx.shard is not None:
        np.save(out / "rows.npy", np.asarray(rows, np.int64))
    _write(out, ids if ctx.shard is None else [ids[i] for i in rows], first, goal, backbone.describe(first.shape[1]))
    ctx.log_metrics(clips=len(rows), tokens=int(first.shape[1]), channels=int(first.shape[2]),
                    pretrained=backbone.pretrained)


def merge(ctx: StageContext) -> None:
    """Reassemble the shards' rows into labels' order."""
    parts = [Path(s["features"]) for s in ctx.shard_outputs]
    rows = np.concatenate([np.load(p / "rows.npy") for p in parts])
    order = np.argsort(rows, kind="stable")
    first = np.concatenate([np.load(p / "first.npy") for p in parts])[order]
    goal = np.concatenate([np.load(p / "goal.npy") for p in parts])[order]
    ids = [r["clip_id"] for p in parts for r in _read_csv(p / "index.csv")]
    ids = [ids[i] for i in order]
    out = Path(ctx.outputs["features"])
    out.mkdir(parents=True, exist_ok=True)
    _write(out, ids, first, goal, json.loads((parts[0] / "backbone.json").read_text()))
    ctx.log_metrics(clips=len(ids), tokens=int(first.shape[1]), channels=int(first.shape[2]))


def _write(out: Path, ids: list[str], first: np.ndarray, goal: np.ndarray, backbone: dict) -> None:
    np.save(out / "first.npy", first.astype(np.float16))
    np.save(out / "goal.npy", goal.astype(np.float16))
    with (out / "index.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["clip_id"])
        w.writerows([c] for c in ids)
    (out / "backbone.json").write_text(json.dumps(backbone, indent=2, sort_keys=True) + "\n")
