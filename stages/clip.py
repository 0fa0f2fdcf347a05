"""Stage `clip`: cut T-frame clips from EPIC-KITCHENS videos (sharded by video).

Inputs: ``epic`` (download root: ``<Pxx>/videos/<vid>.MP4`` or ``<Pxx>/rgb_frames/<vid>.tar|<vid>/``),
``annotations`` (``EPIC_100_*.csv``). Output ``clips``: ``index.csv``,
``frames/<clip_id>/<k>.png``, ``rejections.csv``, ``summary.json``.
Params: see ``palmcast.data.clips.ClipConfig``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from palmcast.data.clips import (
    INDEX_COLUMNS,
    ClipConfig,
    ClipError,
    Rejection,
    cut_clips,
    plan_clips,
    read_rejections,
    read_table,
    rejection_counts,
    sort_rows,
    write_rejections,
    write_table,
)
from palmcast.data.epic import VIDEO_INFO_FILE, read_annotations, read_video_info
from palmcast.engine import StageContext


def _write(out: Path, rows: list[dict[str, str]], rejections: list[Rejection], selected: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_table(out / "index.csv", INDEX_COLUMNS, sort_rows(rows))
    write_rejections(out / "rejections.csv", rejections)
    summary = {"selected": selected, "clips": len(rows), "rejections": rejection_counts(rejections)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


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
    plans, rejections = plan_clips(segments, read_video_info(ann / VIDEO_INFO_FILE), cfg)
    if ctx.shard is not None:
        videos = ctx.shard.take(sorted({p.segment.video_id for p in plans} | {r.video_id for r in rejections}))
        mine = set(videos)
        plans = [p for p in plans if p.segment.video_id in mine]
        rejections = [r for r in rejections if r.video_id in mine]
    selected = len(plans) + len(rejections)
    out = Path(ctx.outputs["clips"])
    result = cut_clips(plans, Path(ctx.inputs["epic"]), out, cfg, ctx.progress)
    rejections += result.rejections
    if ctx.shard is None:
        _require_clips(result.rows, rejections, selected, cfg)
    _write(out, result.rows, rejections, selected)
    ctx.log_metrics(clips=len(result.rows), rejected=len(rejections))


def merge(ctx: StageContext) -> None:
    """Join the shards' tables and frame folders into one ``clips`` output."""
    cfg = ClipConfig.from_params(ctx.params)
    out = Path(ctx.outputs["clips"])
    rows: list[dict[str, str]] = []
    rejections: list[Rejection] = []
    selected = 0
    for shard in ctx.shard_outputs:
        part = Path(shard["clips"])
        shard_rows = read_table(part / "index.csv", INDEX_COLUMNS)
        rows += shard_rows
        rejections += read_rejections(part / "rejections.csv")
        selected += json.loads((part / "summary.json").read_text())["selected"]
        for r in shard_rows:
            for rel in r["frames"].split(";"):  # plain copies: shard artifacts are read-only
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(part / rel, out / rel)
    _require_clips(rows, rejections, selected, cfg)
    _write(out, rows, rejections, selected)
    ctx.log_metrics(clips=len(rows), rejected=len(rejections))
