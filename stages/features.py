"""Stage `features`: frozen image tokens of each labelled clip's first frame and goal (last) frame.

Inputs: ``clips`` (frames), ``labels`` (its ``clips.csv`` fixes the row order; its
``hand_boxes.npy`` and ``hand_joints.npy`` give the hands that ``remove_hands`` inpaints before
encoding), and with ``backbone: world`` the pretrain stage's ``backbone`` (its checkpoint is
copied beside ``backbone.json``, so deployment encodes robot images with the same frozen weights).
Output ``features``: ``first.npy`` / ``goal.npy`` float16 (N, L, C), ``index.csv``
(clip_id, in labels' order), ``backbone.json``, and with ``align_goal``
``goal_aligned.npy`` bool (N,) (False: the clip's homography chain broke and its goal
frame was encoded unwarped). Params: ``backbone`` (world: the pretrain stage's; imagenet: ``arch``/``weights`` as given),
``palmcast.features.BackboneConfig`` (arch, weights: packaged | none | path, input_size [H, W],
grid, seed, batch_size), plus ``remove_hands`` (bool), ``hand_mask`` (joints: a tight mask
from the hand's 21 joints; box: the padded crop box), ``hand_pad`` (box padding, fraction of its size),
``align_goal`` (bool), ``shards`` (read by the engine), ``device`` (auto | cpu | cuda |
cuda:N, `palmcast.runtime.device`) and ``bf16`` (on CUDA, bf16 autocast where the arch allows it).
Each shard's manifest names the device, GPU, torch and CUDA versions it encoded on.
Sharded: each shard encodes a round-robin slice of the rows; ``merge`` restores the order.
The procedure: `palmcast.features.clip_tokens`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from palmcast.engine import StageContext
from palmcast.features import FeaturesError, load_backbone
from palmcast.features.clip_tokens import (
    HAND_MASKS,
    alignment_metrics,
    backbone_config,
    clip_frames,
    encode_clips,
    hand_boxes,
    hand_joints,
    merge_features,
    mirrored_rows,
    write_features,
)
from palmcast.runtime.device import device_record, resolve_device


def run(ctx: StageContext) -> None:
    """Encode this shard's rows (all rows when unsharded)."""
    device = resolve_device(ctx.params.get("device", "auto"), "features.device")  # first: before any work
    bf16 = ctx.params.get("bf16", True)
    if not isinstance(bf16, bool):
        raise FeaturesError(f"features.bf16={bf16!r}: must be true or false")
    labels_dir = Path(ctx.inputs["labels"])
    ids, frames = clip_frames(Path(ctx.inputs["clips"]), labels_dir)
    rows = list(range(len(ids)))
    if ctx.shard is not None:
        rows = ctx.shard.take(rows)
    out = Path(ctx.outputs["features"])
    out.mkdir(parents=True, exist_ok=True)
    cfg = backbone_config(ctx.params, ctx.inputs.get("backbone"), out)
    backbone = load_backbone(cfg, device, bf16)
    mask = ctx.params.get("hand_mask", "box")
    if mask not in HAND_MASKS:
        raise FeaturesError(f"features.hand_mask={mask!r}: valid: {', '.join(HAND_MASKS)}")
    hands = hand_boxes(labels_dir, len(ids)) if ctx.params.get("remove_hands", False) else None
    joints = hand_joints(labels_dir, hands) if hands is not None and mask == "joints" else None
    first, goal, flags = encode_clips(backbone, frames, rows, hands, float(ctx.params.get("hand_pad", 0.25)),
                                      bool(ctx.params.get("align_goal", False)), ctx.progress,
                                      mirrored_rows(labels_dir), joints)
    if ctx.shard is not None:
        np.save(out / "rows.npy", np.asarray(rows, np.int64))
    write_features(out, ids if ctx.shard is None else [ids[i] for i in rows], first, goal,
                   backbone.describe(first.shape[1]), flags)
    ctx.log_metrics(clips=len(rows), tokens=int(first.shape[1]), channels=int(first.shape[2]),
                    pretrained=backbone.pretrained, **alignment_metrics(flags), bf16=backbone.bf16,
                    **device_record(device))


def merge(ctx: StageContext) -> None:
    """Reassemble the shards' rows into labels' order."""
    ctx.log_metrics(**merge_features([Path(s["features"]) for s in ctx.shard_outputs], Path(ctx.outputs["features"])))
