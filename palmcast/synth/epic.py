"""Write EPIC-KITCHENS-100 annotation files: ``EPIC_100_train.csv``, ``EPIC_100_validation.csv``, ``EPIC_100_video_info.csv``.

Columns, order and formats as the dataset ships them (docs/formats.md):
``narration_timestamp`` ``HH:MM:SS.mmm``, ``start/stop_timestamp`` ``HH:MM:SS.ss``,
1-based ``start/stop_frame = max(1, floor(t · fps))``, ``all_nouns`` and
``all_noun_classes`` as Python list literals (the csv module quotes them).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

from palmcast.synth.vocabulary import task as get_task

__all__ = [
    "FULL_COLUMNS",
    "VIDEO_INFO_COLUMNS",
    "AnnotationRow",
    "format_timestamp",
    "write_split",
    "write_video_info",
]

FULL_COLUMNS: tuple[str, ...] = (
    "narration_id", "participant_id", "video_id", "narration_timestamp", "start_timestamp",
    "stop_timestamp", "start_frame", "stop_frame", "narration", "verb", "verb_class", "noun",
    "noun_class", "all_nouns", "all_noun_classes",
)  # fmt: skip
VIDEO_INFO_COLUMNS: tuple[str, ...] = ("video_id", "duration", "fps", "resolution")


def format_timestamp(seconds: float, decimals: int = 2) -> str:
    """``HH:MM:SS.ss`` (``decimals = 2``) or ``HH:MM:SS.mmm`` (3), truncated like EPIC's, never rounded up past the frame."""
    scale = 10**decimals
    total = int(round(seconds * scale))
    hours, rest = divmod(total, 3600 * scale)
    minutes, rest = divmod(rest, 60 * scale)
    secs, frac = divmod(rest, scale)
    return f"{hours:02d}:{minutes:02d}:{secs:02d}.{frac:0{decimals}d}"


@dataclass(frozen=True)
class AnnotationRow:
    """One labelled segment."""

    narration_id: str
    participant_id: str
    video_id: str
    task: str
    start_time: float
    stop_time: float
    fps: float

    def as_dict(self) -> dict[str, str]:
        t = get_task(self.task)
        start = max(1, int(self.start_time * self.fps + 1e-9))
        stop = max(start, int(self.stop_time * self.fps + 1e-9))
        narr_t = self.start_time + 0.35 * (self.stop_time - self.start_time)
        return {
            "narration_id": self.narration_id,
            "participant_id": self.participant_id,
            "video_id": self.video_id,
            "narration_timestamp": format_timestamp(narr_t, 3),
            "start_timestamp": format_timestamp(self.start_time, 2),
            "stop_timestamp": format_timestamp(self.stop_time, 2),
            "start_frame": str(start),
            "stop_frame": str(stop),
            "narration": t.narration,
            "verb": t.verb,
            "verb_class": str(t.verb_class),
            "noun": t.noun,
            "noun_class": str(t.noun_class),
            "all_nouns": repr(list(t.all_nouns)),
            "all_noun_classes": repr(list(t.all_noun_classes)),
        }


def _write(path: Path, columns: tuple[str, ...], rows: list[dict[str, str]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    Path(path).write_text(buf.getvalue())


def write_split(path: Path, rows: list[AnnotationRow]) -> None:
    """One split file, rows sorted by (video_id, start time) as EPIC's are."""
    ordered = sorted(rows, key=lambda r: (r.video_id, r.start_time, r.narration_id))
    _write(path, FULL_COLUMNS, [r.as_dict() for r in ordered])


def write_video_info(path: Path, videos: list[tuple[str, float, float, int, int]]) -> None:
    """``(video_id, duration, fps, width, height)`` rows, sorted by video id."""
    rows = [
        {"video_id": v, "duration": f"{d:.6f}", "fps": repr(float(f)), "resolution": f"{w}x{h}"}
        for v, d, f, w, h in sorted(videos)
    ]
    _write(path, VIDEO_INFO_COLUMNS, rows)
