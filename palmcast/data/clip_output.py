"""The clip stage's output folder as a whole: writing it, its one-line count, and joining shards.

``index.csv``, ``rejections.csv``, ``hand_frames/`` and ``summary.json`` (every segment counted
by what happened to it). A shard writes the same folder for its share of the videos;
:func:`merge_shards` joins the shards' folders into the one the whole run would have written.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

from palmcast.data.clips import (
    HAND_FRAMES_DIR,
    INDEX_COLUMNS,
    ClipConfig,
    ClipError,
    Rejection,
    read_rejections,
    read_table,
    rejection_counts,
    sort_rows,
    write_rejections,
    write_table,
)


def source_counts(rows: Sequence[dict[str, str]]) -> dict[str, int]:
    """{kind: clips}: which kind of source each clip came from (``source: [videos, rgb_frames]``)."""
    sources: dict[str, int] = {}
    for r in rows:  # "P01/videos/P01_01.MP4" -> videos; a bare source names its kind itself
        kind = r["source"].split("/")[1] if r["source"].count("/") >= 2 else r["source"]
        sources[kind] = sources.get(kind, 0) + 1
    return dict(sorted(sources.items()))


def write_output(out: Path, rows: list[dict[str, str]], rejections: list[Rejection], segments: dict[str, int],
                 hand_frames: int) -> dict:
    """Write ``index.csv``, ``rejections.csv`` and ``summary.json`` into ``out``; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    write_table(out / "index.csv", INDEX_COLUMNS, sort_rows(rows))
    write_rejections(out / "rejections.csv", rejections)
    summary = {"selected": segments["selected"], "clips": len(rows), "rejections": rejection_counts(rejections),
               "segments": segments, "sources": source_counts(rows), "hand_frames": hand_frames}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary


def counts_line(summary: dict) -> str:
    """The stage's log line: what happened to every segment read."""
    s = summary["segments"]
    return (f"clip: segments read {s['read']} (+{s['not_in_splits']} in splits not read), filtered by verb "
            f"{s['filtered_verb']}, by noun {s['filtered_noun']}, selected {s['selected']} -> clips "
            f"{summary['clips']}, rejected {sum(summary['rejections'].values())} {summary['rejections']}; "
            f"empty narration_timestamp {s['empty_narration_timestamp']}; sources {summary['sources']}; "
            f"frames for hand tracking {summary['hand_frames']}")


def require_clips(rows: Sequence, rejections: Sequence[Rejection], selected: int, cfg: ClipConfig) -> None:
    """Raise ClipError saying why when a whole run (or the merged shards) made no clip."""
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


def merge_shards(parts: Sequence[Path], out: Path, cfg: ClipConfig) -> dict:
    """Join the shards' output folders ``parts`` into ``out``; returns the merged summary."""
    rows: list[dict[str, str]] = []
    rejections: list[Rejection] = []
    segments: dict[str, int] = {}
    hand_frames = 0
    for part in parts:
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
    require_clips(rows, rejections, segments.get("selected", 0), cfg)
    return write_output(out, rows, rejections, segments, hand_frames)
