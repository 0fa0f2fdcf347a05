"""Stage `clip`: cut T-frame clips from EPIC-KITCHENS videos (sharded by video).

Inputs: ``epic`` (download root: ``<Pxx>/videos/<vid>.MP4`` or ``<Pxx>/rgb_frames/<vid>.tar|<vid>/``),
``annotations`` (``EPIC_100_*.csv``). Output ``clips``: ``index.csv``,
``frames/<clip_id>/<k>.png``, ``rejections.csv``, ``hand_frames/<video_id>.txt`` (the frames
labels reads: run FrankMocap on those only), ``summary.json`` (every segment counted by
what happened to it; `palmcast.data.clip_output`). Params: see ``palmcast.data.clips.ClipConfig``.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.data.clip_output import counts_line, merge_shards, require_clips, write_output
from palmcast.data.clips import ClipConfig, SegmentCounts, cut_clips, plan_clips, write_hand_frames
from palmcast.data.epic import (
    SPLIT_FILES,
    VIDEO_INFO_FILE,
    count_rows,
    read_annotations,
    read_video_info,
)
from palmcast.engine import StageContext


def run(ctx: StageContext) -> None:
    """Plan clips from the annotations, then decode and write this shard's videos."""
    cfg = ClipConfig.from_params(ctx.params)
    ann = Path(ctx.inputs["annotations"])
    segments = read_annotations(ann, cfg.splits)
    counts = SegmentCounts(not_in_splits=sum(count_rows(ann / f) for s, f in SPLIT_FILES.items() if s not in cfg.splits))
    plans, rejections = plan_clips(segments, read_video_info(ann / VIDEO_INFO_FILE), cfg, counts)
    if ctx.shard is not None:
        videos = ctx.shard.take(sorted({p.segment.video_id for p in plans} | {r.video_id for r in rejections}))
        mine = set(videos)
        plans = [p for p in plans if p.segment.video_id in mine]
        rejections = [r for r in rejections if r.video_id in mine]
    segs = counts.as_dict()
    segs["selected"] = len(plans) + len(rejections)  # a shard's share; merge adds them up
    out = Path(ctx.outputs["clips"])
    result = cut_clips(plans, Path(ctx.inputs["epic"]), out, cfg, ctx.progress)
    rejections += result.rejections
    if ctx.shard is None:  # a shard may hold no clip; the merge refuses an empty whole
        require_clips(result.rows, rejections, counts.selected, cfg)
    summary = write_output(out, result.rows, rejections, segs, write_hand_frames(out, result.hand_frames))
    if ctx.shard is None:
        ctx.log.info(counts_line(summary))
    ctx.log_metrics(clips=len(result.rows), rejected=len(rejections))


def merge(ctx: StageContext) -> None:
    """Join the shards' tables, frame folders and hand-frame lists into one ``clips`` output."""
    parts = [Path(shard["clips"]) for shard in ctx.shard_outputs]
    summary = merge_shards(parts, Path(ctx.outputs["clips"]), ClipConfig.from_params(ctx.params))
    ctx.log.info(counts_line(summary))
    ctx.log_metrics(clips=summary["clips"], rejected=sum(summary["rejections"].values()))
