"""Cut T-frame clips out of EPIC-KITCHENS segments.

A segment that passes the verb/noun filters yields one clip starting at its start
frame plus ``offset`` seconds, spanning ``seconds`` at the video's own fps (from
``EPIC_100_video_info.csv``). Its T frames are evenly spaced, first = o_1 and
last = the goal image:

.. math:: f_k = f_0 + \\lfloor k \\cdot \\mathrm{seconds} \\cdot \\mathrm{fps} / (T-1) + 1/2 \\rfloor,
          \\quad k = 0..T-1.

Segments whose clip runs past the end of the video, missing videos and
unreadable frames become counted :class:`Rejection` rows, never exceptions; every
segment read is counted by what happened to it (:class:`SegmentCounts`). Two
segments with one clip id (narration id) in different splits are refused.

``source`` is an ordered preference (``[videos, rgb_frames]``): each video is read
from the first source that holds it, and each clip records the file it came from.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from palmcast.config import build, one_of
from palmcast.data.epic import VIDEO_INFO_FILE, Segment, VideoInfo, frame_to_time
from palmcast.data.video import BACKENDS, SOURCES, VideoError, find_source, open_reader
from palmcast.errors import PalmcastError

INDEX_COLUMNS = (
    "clip_id", "narration_id", "participant_id", "video_id", "split", "verb", "noun", "verb_class",
    "noun_class", "narration", "fps", "start_frame", "stop_frame", "frame_numbers", "timestamps",
    "frames", "width", "height", "source",
)  # fmt: skip
REJECTION_COLUMNS = ("reason", "narration_id", "video_id", "detail")
SPLIT_ORDER = {"train": 0, "validation": 1, "test": 2}


class ClipError(PalmcastError, ValueError):
    """Bad clip parameters, or no usable clip at all."""


@dataclass(frozen=True)
class ClipConfig:
    """Parameters of the clip stage (``ClipConfig.from_params`` validates a params dict)."""

    verbs: tuple[str, ...] = ()  # empty: any verb
    nouns: tuple[str, ...] = ()  # empty: any noun
    seconds: float = 2.0
    T: int = 7
    offset: float = 0.0  # seconds after the segment's start frame
    splits: tuple[str, ...] = ("train", "validation")
    source: tuple[str, ...] = ("videos",)  # ordered preference: the first that holds a video is read
    backend: str = "av"
    image_size: tuple[int, int] | None = None  # (W, H); None keeps the native size
    hand_margin: int = 1  # video frames either side of each sampled frame listed for hand tracking

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (clip.)
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ClipError(f"seconds: {self.seconds!r} must be a positive number")
        if self.T < 2:
            raise ClipError(f"T: {self.T!r} must be an integer >= 2")
        if not (self.offset >= 0 and math.isfinite(self.offset)):
            raise ClipError(f"offset: {self.offset!r} must be >= 0 seconds")
        bad_src = [v for v in self.source if v not in SOURCES]
        if bad_src or not self.source or len(set(self.source)) != len(self.source):
            shown = self.source[0] if len(self.source) == 1 else list(self.source)
            raise ClipError(f"source: {shown!r} is not one of {', '.join(SOURCES)}, or an ordered list of them "
                            "without repeats, e.g. [videos, rgb_frames]")
        if isinstance(self.hand_margin, bool) or not isinstance(self.hand_margin, int) or self.hand_margin < 0:
            raise ClipError(f"hand_margin: {self.hand_margin!r} must be an integer >= 0")
        check_filters(self)
        problem = one_of("backend", self.backend, tuple(BACKENDS))
        if problem:
            raise ClipError(problem)
        bad = [s for s in self.splits if s not in SPLIT_ORDER]
        if bad or not self.splits:
            raise ClipError(f"splits: {list(self.splits)!r}; valid: {', '.join(SPLIT_ORDER)}")
        if self.image_size is not None and (len(self.image_size) != 2 or min(self.image_size) < 8):
            raise ClipError(f"image_size: {list(self.image_size)!r} must be null or [W, H] >= 8")

    @classmethod
    def from_params(cls, params: dict) -> ClipConfig:
        """Build from a stage's params dict; unknown keys are an error naming the valid ones."""
        p = {k: v for k, v in params.items() if k != "shards"}  # the engine's shard count
        for key in ("verbs", "nouns", "splits"):
            if key in p:
                if isinstance(p[key], str) or not isinstance(p[key], list | tuple):
                    raise ClipError(f"clip.{key}: {p[key]!r} must be a list of strings")
                p[key] = tuple(str(v) for v in p[key])
        if "source" in p:
            src = p["source"]
            p["source"] = (src,) if isinstance(src, str) else tuple(src) if isinstance(src, list | tuple) else src
        if p.get("image_size") is not None:
            p["image_size"] = tuple(int(v) for v in p["image_size"])
        return build(cls, p, "clip", ClipError)


@dataclass(frozen=True)
class ClipPlan:
    """Which frames one clip takes."""

    clip_id: str
    segment: Segment
    info: VideoInfo
    frame_numbers: tuple[int, ...]

    @property
    def timestamps(self) -> tuple[float, ...]:
        return tuple(frame_to_time(n, self.info.fps) for n in self.frame_numbers)


@dataclass(frozen=True)
class Rejection:
    """A segment left out, with the reason (a short key) and a one-line detail."""

    reason: str
    narration_id: str
    video_id: str
    detail: str


@dataclass
class ClipResult:
    """Index rows written and segments rejected."""

    rows: list[dict[str, str]] = field(default_factory=list)
    rejections: list[Rejection] = field(default_factory=list)
    hand_frames: dict[str, list[int]] = field(default_factory=dict)  # video_id -> frames labels reads


@dataclass
class SegmentCounts:
    """What happened to every segment of the annotation files (``summary.json`` → ``segments``)."""

    read: int = 0  # rows of the splits in ``splits``
    not_in_splits: int = 0  # rows of split files present but not listed in ``splits``
    filtered_verb: int = 0
    filtered_noun: int = 0  # passed the verb filter, not the noun filter
    selected: int = 0  # passed both: each becomes a clip or a rejection
    empty_narration_timestamp: int = 0  # of the rows read (allowed; counted)

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


def selected(segment: Segment, cfg: ClipConfig) -> bool:
    """Whether a segment's verb and noun pass the filters (case-insensitive, empty = any)."""
    verbs = {v.lower() for v in cfg.verbs}
    nouns = {n.lower() for n in cfg.nouns}
    return (not verbs or segment.verb.lower() in verbs) and (not nouns or segment.noun.lower() in nouns)


def clip_frames(start_frame: int, fps: float, cfg: ClipConfig) -> tuple[int, ...]:
    """The T evenly spaced 1-based frame numbers of a clip starting at a segment's start frame."""
    f0 = start_frame + int(math.floor(cfg.offset * fps + 0.5))
    span = cfg.seconds * fps
    return tuple(f0 + int(math.floor(k * span / (cfg.T - 1) + 0.5)) for k in range(cfg.T))


def check_filters(cfg: ClipConfig) -> None:
    """The test split has no verb or noun columns: filtering it would silently drop all of it."""
    if "test" in cfg.splits and (cfg.verbs or cfg.nouns):
        raise ClipError(
            f"clip: split 'test' (EPIC_100_test_timestamps.csv, 8 columns) has no verb or noun, so filters "
            f"verbs={list(cfg.verbs)} nouns={list(cfg.nouns)} would drop all of it; remove 'test' from "
            "clip.splits or empty clip.verbs and clip.nouns"
        )


def plan_clips(segments: Iterable[Segment], infos: dict[str, VideoInfo], cfg: ClipConfig,
               counts: SegmentCounts | None = None) -> tuple[list[ClipPlan], list[Rejection]]:
    """Filter segments and choose each clip's frames; reject what cannot fit in its video.

    ``counts`` (if given) is filled with what happened to each segment. A clip id seen twice
    (the same narration id in two splits) is refused naming both rows.
    """
    counts = counts if counts is not None else SegmentCounts()
    verbs = {v.lower() for v in cfg.verbs}
    nouns = {n.lower() for n in cfg.nouns}
    plans: list[ClipPlan] = []
    rejections: list[Rejection] = []
    first_row: dict[str, str] = {}
    for seg in segments:
        counts.read += 1
        counts.empty_narration_timestamp += seg.narration_timestamp is None
        other = first_row.setdefault(seg.narration_id, seg.source)
        if other != seg.source:
            raise ClipError(f"{seg.source}: clip id {seg.narration_id!r} is also the id of {other}; the two "
                            f"clips would share frames/{seg.narration_id}/ (narration ids must be unique across splits)")
        if verbs and seg.verb.lower() not in verbs:
            counts.filtered_verb += 1
            continue
        if nouns and seg.noun.lower() not in nouns:
            counts.filtered_noun += 1
            continue
        counts.selected += 1
        info = infos.get(seg.video_id)
        if info is None:
            rejections.append(Rejection("no_video_info", seg.narration_id, seg.video_id,
                                        f"{seg.source}: video {seg.video_id} is not in EPIC_100_video_info.csv"))
            continue
        if seg.start_frame > info.num_frames:
            rejections.append(Rejection("frames_beyond_video", seg.narration_id, seg.video_id,
                                        f"{seg.source}: start_frame {seg.start_frame} is beyond the video "
                                        f"({info.num_frames} frames at {info.fps:g} fps)"))
            continue
        frames = clip_frames(seg.start_frame, info.fps, cfg)
        if frames[-1] > info.num_frames:
            rejections.append(Rejection("past_end", seg.narration_id, seg.video_id,
                                        f"{seg.source}: clip frames {frames[0]}..{frames[-1]} run past the end "
                                        f"({info.num_frames} frames)"))
            continue
        plans.append(ClipPlan(seg.narration_id, seg, info, frames))
    return plans, rejections


def _resize(img: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or (img.shape[1], img.shape[0]) == tuple(size):
        return img
    return cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Lossless, byte-stable PNG of an RGB (H, W, 3) uint8 image."""
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise ClipError(f"{path}: PNG encoding failed")
    path.write_bytes(buf.tobytes())


def _row(plan: ClipPlan, frames: Sequence[str], width: int, height: int, source: str) -> dict[str, str]:
    s = plan.segment
    return {
        "clip_id": plan.clip_id, "narration_id": s.narration_id, "participant_id": s.participant_id,
        "video_id": s.video_id, "split": s.split, "verb": s.verb, "noun": s.noun,
        "verb_class": "" if s.verb_class is None else str(s.verb_class),
        "noun_class": "" if s.noun_class is None else str(s.noun_class),
        "narration": s.narration, "fps": repr(plan.info.fps), "start_frame": str(s.start_frame),
        "stop_frame": str(s.stop_frame), "frame_numbers": ";".join(map(str, plan.frame_numbers)),
        "timestamps": ";".join(f"{t:.6f}" for t in plan.timestamps), "frames": ";".join(frames),
        "width": str(width), "height": str(height), "source": source,
    }  # fmt: skip


def cut_video(plans: Sequence[ClipPlan], epic_root: Path, out_dir: Path, cfg: ClipConfig) -> ClipResult:
    """Read and write the frames of all clips of one video (one reader, one seek per clip),
    from the first source in ``cfg.source`` that holds the video."""
    result = ClipResult()
    if not plans:
        return result
    seg = plans[0].segment
    path = next((p for src in cfg.source if (p := find_source(epic_root, seg.participant_id, seg.video_id, src))), None)
    if path is None:
        where = " or ".join(str(Path(epic_root) / seg.participant_id / src) for src in cfg.source)
        for p in plans:
            result.rejections.append(Rejection("missing_video", p.clip_id, seg.video_id,
                                               f"{where}: no {seg.video_id} found"))
        return result
    try:
        reader = open_reader(path, cfg.backend, fps=plans[0].info.fps)
    except VideoError as e:
        result.rejections.extend(Rejection("unreadable_video", p.clip_id, seg.video_id, str(e)) for p in plans)
        return result
    try:
        wrong = rate_mismatch(reader, plans[0].info, path, cfg.seconds)
        if wrong is not None:  # every frame number and timestamp of this video would be off
            result.rejections.extend(Rejection("fps_mismatch", p.clip_id, seg.video_id, wrong) for p in plans)
            return result
        for plan in sorted(plans, key=lambda p: p.frame_numbers):
            if plan.frame_numbers[-1] > reader.num_frames:
                result.rejections.append(Rejection("past_end", plan.clip_id, seg.video_id,
                                                   f"{path}: clip frames up to {plan.frame_numbers[-1]} run past "
                                                   f"the end ({reader.num_frames} frames decoded)"))
                continue
            try:
                images = reader.read(plan.frame_numbers)
            except VideoError as e:
                result.rejections.append(Rejection("unreadable_frame", plan.clip_id, seg.video_id, str(e)))
                continue
            names = [f"frames/{plan.clip_id}/{k}.png" for k in range(len(images))]
            for name, img in zip(names, images, strict=True):
                write_png(out_dir / name, _resize(img, cfg.image_size))
            h, w = images[0].shape[:2]
            result.rows.append(_row(plan, names, w, h, path.relative_to(epic_root).as_posix()))
            wanted = result.hand_frames.setdefault(seg.video_id, [])
            wanted += hand_frames(plan.frame_numbers, cfg.hand_margin, reader.num_frames)
    finally:
        reader.close()
    for vid, frames in result.hand_frames.items():
        result.hand_frames[vid] = sorted(set(frames))
    return result


FPS_TOLERANCE = 0.01  # relative; EPIC's 59.9400599 against a container's 60000/1001 is 1e-8


def rate_mismatch(reader: object, info: VideoInfo, path: Path, seconds: float) -> str | None:
    """Why ``info.fps`` (EPIC_100_video_info.csv) is not this video's rate, or None.

    A video's container rate must agree within 1%; an ``rgb_frames`` tar or folder holding every frame
    1..N must hold duration x fps frames within 1% (at least 3 frames): the annotations' frame numbers
    are at the declared rate, so a wrong one cuts clips of the wrong length at the wrong times."""
    fps = getattr(reader, "container_fps", None)
    if fps is not None and abs(fps - info.fps) > FPS_TOLERANCE * info.fps:
        return (f"{path}: the video runs at {fps:.4g} fps but {VIDEO_INFO_FILE} declares {info.fps:.4g} for "
                f"{info.video_id}: its clips would span {seconds * info.fps / fps:.3g} s, not {seconds:g} s; correct "
                f"the fps in {VIDEO_INFO_FILE} (or use the video it describes)")
    n, want = getattr(reader, "num_frames", 0), info.num_frames
    if fps is None and getattr(reader, "dense", False) and abs(n - want) > max(3, FPS_TOLERANCE * want):
        return (f"{path}: holds {n} frames but {VIDEO_INFO_FILE} gives {info.video_id} {info.duration:g} s at "
                f"{info.fps:.4g} fps = {want} frames (the frames imply {n / info.duration:.4g} fps); correct the fps "
                f"in {VIDEO_INFO_FILE} (or use the frames it describes)")
    return None


def hand_frames(frame_numbers: Iterable[int], margin: int, num_frames: int) -> list[int]:
    """The frames labels may read for these sampled frames: each one and ``margin`` either side
    (its ``search_frames`` neighbours), inside 1..num_frames, sorted."""
    return sorted({n + d for n in frame_numbers for d in range(-margin, margin + 1) if 1 <= n + d <= num_frames})


def sort_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Canonical row order: split, video, start frame, narration id."""
    return sorted(rows, key=lambda r: (SPLIT_ORDER.get(r["split"], 9), r["video_id"], int(r["start_frame"]), r["narration_id"]))


def sort_rejections(rejections: list[Rejection]) -> list[Rejection]:
    return sorted(rejections, key=lambda r: (r.video_id, r.narration_id, r.reason, r.detail))


def cut_clips(plans: Sequence[ClipPlan], epic_root: Path, out_dir: Path, cfg: ClipConfig,
              progress: Callable[[Iterable, int, str], Iterable] | None = None) -> ClipResult:
    """Cut every planned clip, video by video."""
    by_video: dict[str, list[ClipPlan]] = {}
    for p in plans:
        by_video.setdefault(p.segment.video_id, []).append(p)
    videos = sorted(by_video)
    it: Iterable[str] = progress(videos, len(videos), "clip videos") if progress else videos
    result = ClipResult()
    for vid in it:
        part = cut_video(by_video[vid], epic_root, out_dir, cfg)
        result.rows.extend(part.rows)
        result.rejections.extend(part.rejections)
        result.hand_frames.update(part.hand_frames)
    result.rows = sort_rows(result.rows)
    return result


HAND_FRAMES_DIR = "hand_frames"


def write_hand_frames(out_dir: Path, hand_frames: dict[str, list[int]]) -> int:
    """``hand_frames/<video_id>.txt``: the 1-based EPIC frames labels reads (one per line), so hand
    tracking runs on those only (``python -m palmcast.data.hand_frames``); returns the frame count."""
    folder = Path(out_dir) / HAND_FRAMES_DIR
    folder.mkdir(parents=True, exist_ok=True)
    for vid, frames in sorted(hand_frames.items()):
        (folder / f"{vid}.txt").write_text("".join(f"{n}\n" for n in frames))
    return sum(len(f) for f in hand_frames.values())


def write_table(path: Path, columns: Sequence[str], rows: Iterable[dict[str, str]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def read_table(path: Path, columns: Sequence[str], error: type[Exception] = ClipError) -> list[dict[str, str]]:
    """The rows of a CSV with at least ``columns``; a missing file or column raises ``error`` naming it."""
    if not path.is_file():
        raise error(f"{path}: file not found")
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise error(f"{path}: missing column(s) {missing}; expected {list(columns)}")
        return list(reader)


def frame_paths(clips_dir: Path) -> dict[str, list[Path]]:
    """clip_id -> paths of its T sampled frames, from the clip stage's ``index.csv``."""
    rows = read_table(clips_dir / "index.csv", ("clip_id", "frames"))
    return {r["clip_id"]: [clips_dir / f for f in r["frames"].split(";")] for r in rows}


def write_rejections(path: Path, rejections: Iterable[Rejection]) -> None:
    write_table(path, REJECTION_COLUMNS, (
        {"reason": r.reason, "narration_id": r.narration_id, "video_id": r.video_id, "detail": r.detail}
        for r in sort_rejections(list(rejections))
    ))  # fmt: skip


def read_rejections(path: Path) -> list[Rejection]:
    return [Rejection(r["reason"], r["narration_id"], r["video_id"], r["detail"]) for r in read_table(path, REJECTION_COLUMNS)]


def rejection_counts(rejections: Iterable[Rejection]) -> dict[str, int]:
    """{reason: count}, sorted by reason."""
    return dict(sorted(Counter(r.reason for r in rejections).items()))
