"""EPIC-KITCHENS-100 annotation files: reading, validation, frame/time conversion.

Reads ``EPIC_100_train.csv`` / ``EPIC_100_validation.csv`` (15 columns), the
8-column test file (``EPIC_100_test_timestamps.csv``) and
``EPIC_100_video_info.csv`` exactly as the dataset ships them (docs/formats.md).
Every problem is one :class:`EpicError` line naming the file, the row and what
is wrong.

Frame convention: EPIC frame numbers are 1-based at the video's own fps; frame
``n`` is decoded video frame ``n - 1`` (0-based) and shows time ``(n - 1) / fps``.
A time maps to ``max(1, floor(t · fps))`` as the annotations do.
"""

from __future__ import annotations

import ast
import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

from palmcast.errors import PalmcastError

FULL_COLUMNS = (
    "narration_id",
    "participant_id",
    "video_id",
    "narration_timestamp",
    "start_timestamp",
    "stop_timestamp",
    "start_frame",
    "stop_frame",
    "narration",
    "verb",
    "verb_class",
    "noun",
    "noun_class",
    "all_nouns",
    "all_noun_classes",
)
TEST_COLUMNS = FULL_COLUMNS[:8]
VIDEO_INFO_COLUMNS = ("video_id", "duration", "fps", "resolution")
SPLIT_FILES = {
    "train": "EPIC_100_train.csv",
    "validation": "EPIC_100_validation.csv",
    "test": "EPIC_100_test_timestamps.csv",
}
VIDEO_INFO_FILE = "EPIC_100_video_info.csv"

_TIMESTAMP = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2}(?:\.\d+)?)$")
_RESOLUTION = re.compile(r"^(\d+)x(\d+)$")


class EpicError(PalmcastError, ValueError):
    """An EPIC-KITCHENS annotation file that is missing or malformed."""


@dataclass(frozen=True)
class Segment:
    """One annotated action segment (a row of a split file)."""

    narration_id: str
    participant_id: str
    video_id: str
    split: str
    narration_timestamp: float | None
    start_timestamp: float
    stop_timestamp: float
    start_frame: int
    stop_frame: int
    narration: str = ""
    verb: str = ""
    verb_class: int | None = None
    noun: str = ""
    noun_class: int | None = None
    all_nouns: tuple[str, ...] = ()
    all_noun_classes: tuple[int, ...] = ()
    source: str = ""  # "<file>:<row>" for messages


@dataclass(frozen=True)
class VideoInfo:
    """A row of ``EPIC_100_video_info.csv``."""

    video_id: str
    duration: float
    fps: float
    width: int
    height: int

    @property
    def num_frames(self) -> int:
        """Frames in the video by its metadata: floor(duration · fps)."""
        return int(math.floor(self.duration * self.fps + 1e-6))


def parse_timestamp(text: str) -> float:
    """``HH:MM:SS.ss`` / ``HH:MM:SS.mmm`` -> seconds (raises ValueError)."""
    m = _TIMESTAMP.match(text.strip())
    if not m:
        raise ValueError(f"timestamp {text!r} is not HH:MM:SS.ss")
    hours, minutes, seconds = int(m.group(1)), int(m.group(2)), float(m.group(3))
    if minutes >= 60 or seconds >= 60:
        raise ValueError(f"timestamp {text!r} has minutes or seconds >= 60")
    return hours * 3600.0 + minutes * 60.0 + seconds


def frame_to_time(frame: int, fps: float) -> float:
    """Time in seconds shown by 1-based EPIC frame ``frame``: (frame - 1) / fps."""
    return (frame - 1) / fps


def time_to_frame(seconds: float, fps: float) -> int:
    """1-based EPIC frame of a time, as the annotations round it: max(1, floor(t · fps))."""
    return max(1, int(math.floor(seconds * fps + 1e-9)))


def _read_rows(path: Path, required: tuple[str, ...]) -> tuple[list[str], list[dict[str, str]]]:
    if not path.is_file():
        raise EpicError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's byte-order mark is no column name
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            missing = [c for c in required if c not in header]
            if missing:
                raise EpicError(
                    f"{path}: missing column(s) {missing}; expected columns {list(required)}"
                )
            rows = []
            for row in reader:
                if None in row or any(v is None for v in row.values()):
                    raise EpicError(
                        f"{path}:{reader.line_num}: row has {len([v for v in row.values() if v is not None])}"
                        f" fields, header has {len(header)}"
                    )
                rows.append(row)
    except UnicodeDecodeError as e:
        raise EpicError(f"{path}: not UTF-8 text ({e.reason})") from e
    except csv.Error as e:
        raise EpicError(f"{path}: malformed CSV ({e})") from e
    return header, rows


def _int(value: str, column: str, where: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise EpicError(f"{where}: column {column}={value!r} is not an integer") from None


def _float(value: str, column: str, where: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise EpicError(f"{where}: column {column}={value!r} is not a number") from None
    if not math.isfinite(x):
        raise EpicError(f"{where}: column {column}={value!r} is not finite")
    return x


def _time(value: str, column: str, where: str, *, optional: bool = False) -> float | None:
    if optional and value.strip() == "":
        return None
    try:
        return parse_timestamp(value)
    except ValueError as e:
        raise EpicError(f"{where}: column {column}: {e}") from None


# The lists as EPIC writes them (``['tap', 'water']``, ``[8, 10]``), parsed without ast (which
# compiles every cell: half the planning time over 90k rows); anything else goes to ast.literal_eval.
_STR_LIST = re.compile(r"^\[\s*(?:'[^'\\]*'(?:\s*,\s*'[^'\\]*')*)?\s*\]$")
_STR_ITEM = re.compile(r"'([^'\\]*)'")
_INT_LIST = re.compile(r"^\[\s*(?:-?\d+(?:\s*,\s*-?\d+)*)?\s*\]$")
_INT_ITEM = re.compile(r"-?\d+")


def _literal_list(value: str, column: str, where: str, kind: type) -> tuple:
    if kind is str and _STR_LIST.match(value):
        return tuple(_STR_ITEM.findall(value))
    if kind is int and _INT_LIST.match(value):
        return tuple(int(v) for v in _INT_ITEM.findall(value))
    try:
        parsed = ast.literal_eval(value)  # literals only: never evaluates code
    except (ValueError, SyntaxError):
        raise EpicError(f"{where}: column {column}={value!r} is not a list literal") from None
    if not isinstance(parsed, list | tuple) or not all(isinstance(v, kind) for v in parsed):
        raise EpicError(f"{where}: column {column}={value!r} is not a list of {kind.__name__}")
    return tuple(parsed)


def read_split(path: Path, split: str) -> list[Segment]:
    """All segments of one split file; the test split's 8 columns leave verb/noun empty."""
    path = Path(path)
    full = split != "test"
    _, rows = _read_rows(path, FULL_COLUMNS if full else TEST_COLUMNS)
    segments: list[Segment] = []
    seen: set[str] = set()
    for i, row in enumerate(rows, start=2):  # row 1 is the header
        where = f"{path}:{i}"
        nid = row["narration_id"].strip()
        if not nid:
            raise EpicError(f"{where}: empty narration_id")
        if nid in seen:
            raise EpicError(f"{where}: duplicate narration_id {nid!r}")
        seen.add(nid)
        start, stop = _int(row["start_frame"], "start_frame", where), _int(row["stop_frame"], "stop_frame", where)
        if start < 1 or stop < start:
            raise EpicError(f"{where}: frames start={start}, stop={stop}; need 1 <= start_frame <= stop_frame")
        extra = {}
        if full:
            extra = dict(
                narration=row["narration"],
                verb=row["verb"].strip(),
                verb_class=_int(row["verb_class"], "verb_class", where),
                noun=row["noun"].strip(),
                noun_class=_int(row["noun_class"], "noun_class", where),
                all_nouns=_literal_list(row["all_nouns"], "all_nouns", where, str),
                all_noun_classes=_literal_list(row["all_noun_classes"], "all_noun_classes", where, int),
            )
        segments.append(
            Segment(
                narration_id=nid,
                participant_id=row["participant_id"].strip(),
                video_id=row["video_id"].strip(),
                split=split,
                narration_timestamp=_time(row["narration_timestamp"], "narration_timestamp", where, optional=True),
                start_timestamp=_time(row["start_timestamp"], "start_timestamp", where),  # type: ignore[arg-type]
                stop_timestamp=_time(row["stop_timestamp"], "stop_timestamp", where),  # type: ignore[arg-type]
                start_frame=start,
                stop_frame=stop,
                source=where,
                **extra,
            )
        )
    return segments


def read_annotations(root: Path, splits: list[str] | tuple[str, ...]) -> list[Segment]:
    """Segments of the named splits (``train``, ``validation``, ``test``) under ``root``, in file order."""
    out: list[Segment] = []
    for split in splits:
        if split not in SPLIT_FILES:
            raise EpicError(f"unknown split {split!r}; valid splits: {sorted(SPLIT_FILES)}")
        out.extend(read_split(Path(root) / SPLIT_FILES[split], split))
    return out


def count_rows(path: Path) -> int:
    """Data rows of a CSV (0 if the file is absent): how many segments a split not read holds."""
    path = Path(path)
    if not path.is_file():
        return 0
    with path.open(newline="", encoding="utf-8-sig") as f:
        return max(0, sum(1 for _ in csv.reader(f)) - 1)


def read_video_info(path: Path) -> dict[str, VideoInfo]:
    """``EPIC_100_video_info.csv`` -> {video_id: VideoInfo}."""
    path = Path(path)
    _, rows = _read_rows(path, VIDEO_INFO_COLUMNS)
    infos: dict[str, VideoInfo] = {}
    for i, row in enumerate(rows, start=2):
        where = f"{path}:{i}"
        vid = row["video_id"].strip()
        fps = _float(row["fps"], "fps", where)
        duration = _float(row["duration"], "duration", where)
        if fps <= 0 or duration <= 0:
            raise EpicError(f"{where}: fps={fps} and duration={duration} must be positive")
        m = _RESOLUTION.match(row["resolution"].strip())
        if not m:
            raise EpicError(f"{where}: resolution {row['resolution']!r} is not WIDTHxHEIGHT")
        if vid in infos:
            raise EpicError(f"{where}: duplicate video_id {vid!r}")
        infos[vid] = VideoInfo(vid, duration, fps, int(m.group(1)), int(m.group(2)))
    return infos
