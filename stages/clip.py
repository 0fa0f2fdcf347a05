"""Stage `clip`: cut T-frame clips from EPIC-KITCHENS videos (sharded by video).

Inputs: ``epic`` (download root: ``<Pxx>/videos/<vid>.MP4`` or ``<Pxx>/rgb_frames/<vid>.tar|<vid>/``),
``annotations`` (``EPIC_100_*.csv``). Output ``clips``: ``index.csv``,
``frames/<clip_id>/<k>.png``, ``rejections.csv``, ``hand_frames/<video_id>.txt`` (the frames
labels reads: run FrankMocap on those only), ``summary.json`` (every segment counted by
what happened to it). Params: see ``palmcast.data.clips.ClipConfig``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from palmcast.data.clips import (
    HAND_FRAMES_DIR,
    INDEX_COLUMNS,
    ClipConfig,
    ClipError,
    Rejection,
    SegmentCounts,
    cut_clips,
    plan_clips,
    read_rejections,
    read_table,
    rejection_counts,
    sort_rows,
    write_hand_frames,
    write_rejections,
    write_table,
)
from palmcast.data.epic import (
    SPLIT_FILES,
    VIDEO_INFO_FILE,
    count_rows,
    read_annotations,
    read_video_info,
)
from palmcast.engine import StageContext


def _write(out: Path, rows: list[dict[str, str]], rejections: list[Rejection], segments: dict[str, int],
           hand_frames: int) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    write_table(out / "index.csv", INDEX_COLUMNS, sort_rows(rows))
    write_rejections(out / "rejections.csv", rejections)
    sources: dict[str, int] = {}
    for r in rows:  # which kind of source each clip came from (source: [videos, rgb_frames])
        kind = r["source"].split("/")[1] if r["source"].count("/") >= 2 else r["source"]
        sources[kind] = sources.get(kind, 0) + 1
    summary = {"selected": segments["selected"], "clips": len(rows), "rejections": rejection_counts(rejections),
               "segments": segments, "sources": dict(sorted(sources.items())), "hand_frames": hand_frames}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


def _counts_line(summary: dict) -> str:
    s = summary["segments"]
    return (f"clip: segments read {s['read']} (+{s['not_in_splits']} in splits not read), filtered by verb "
            f"{s['filtered_verb']}, by noun {s['filtered_noun']}, selected {s['selected']} -> clips "
            f"{summary['clips']}, rejected {sum(summary['rejections'].values())} {summary['rejections']}; "
            f"empty narration_timestamp {s['empty_narration_timestamp']}; sources {summary['sources']}; "
            f"frames for hand tracking {summary['hand_frames']}")


def _require_clips(rows: list, rejections: list[Rejection], selected: int, cfg: ClipConfig) -> None:
    if rows:
        return
    if selected == 0:
        raise ClipError(
            f"clip: no segment in splits {list(cfg.splits)} matches verbs {list(cfg.verbs) or 'any'} "
            f"and nouns {list(cfg.nouns) or 'any'}; widen the filters"
        )
    first = rejections[0].detail if rejections else ""
    raise ClipError(
        f"clip: no usable clip: all {selected} selected segments were rejected "
        f"({rejection_counts(rejections)}); first: {first}"
    )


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
    if ctx.shard is None:
        _require_clips(result.rows, rejections, counts.selected, cfg)
    summary = _write(out, result.rows, rejections, segs, write_hand_frames(out, result.hand_frames))
    if ctx.shard is None:
        ctx.log.info(_counts_line(summary))
    ctx.log_metrics(clips=len(result.rows), rejected=len(rejections))


def merge(ctx: StageContext) -> None:
    """Join the shards' tables, frame folders and hand-frame lists into one ``clips`` output."""
    cfg = ClipConfig.from_params(ctx.params)
    out = Path(ctx.outputs["clips"])
    rows: list[dict[str, str]] = []
    rejections: list[Rejection] = []
    segments: dict[str, int] = {}
    hand_frames = 0
    for shard in ctx.shard_outputs:
        part = Path(shard["clips"])
        shard_rows = read_table(part / "index.csv", INDEX_COLUMNS)
        rows += shard_rows
        rejections += read_rejections(part / "rejections.csv")
        summary = json.loads((part / "summary.json").read_text())
        # every shard reads and counts all segments; only the selected ones are split between them
        segments = segments or dict(summary["segments"], selected=0)
        segments["selected"] += summary["segments"]["selected"]
        hand_frames += summary["hand_frames"]
        for r in shard_rows:
            for rel in r["frames"].split(";"):  # plain copies: shard artifacts are read-only
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(part / rel, out / rel)
        (out / HAND_FRAMES_DIR).mkdir(parents=True, exist_ok=True)
        for lst in sorted((part / HAND_FRAMES_DIR).glob("*.txt")):
            shutil.copyfile(lst, out / HAND_FRAMES_DIR / lst.name)
    _require_clips(rows, rejections, segments.get("selected", 0), cfg)
    summary = _write(out, rows, rejections, segments, hand_frames)
    ctx.log.info(_counts_line(summary))
    ctx.log_metrics(clips=len(rows), rejected=len(rejections))
