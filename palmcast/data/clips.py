"""Cut T-frame clips out of EPIC-KITCHENS segments.

A segment that passes the verb/noun filters yields one clip starting at its start
frame plus ``offset`` seconds, spanning ``seconds`` at the video's own fps (from
``EPIC_100_video_info.csv``). Its T frames are evenly spaced, first = o_1 and
last = the goal image:

.. math:: f_k = f_0 + \\lfloor k \\cdot \\mathrm{seconds} \\cdot \\mathrm{fps} / (T-1) + 1/2 \\rfloor,
          \\quad k = 0..T-1.

Segments whose clip runs past the end of the video, missing videos and
unreadable frames become counted :class:`Rejection` rows, never exceptions.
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
from palmcast.data.epic import Segment, VideoInfo, frame_to_time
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
    source: str = "videos"
    backend: str = "av"
    image_size: tuple[int, int] | None = None  # (W, H); None keeps the native size

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (clip.)
        if not (self.seconds > 0 and math.isfinite(self.seconds)):
            raise ClipError(f"seconds: {self.seconds!r} must be a positive number")
        if self.T < 2:
            raise ClipError(f"T: {self.T!r} must be an integer >= 2")
        if not (self.offset >= 0 and math.isfinite(self.offset)):
            raise ClipError(f"offset: {self.offset!r} must be >= 0 seconds")
        for name, valid in (("source", SOURCES), ("backend", BACKENDS)):
            problem = one_of(name, getattr(self, name), tuple(valid))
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


def plan_clips(segments: Iterable[Segment], infos: dict[str, VideoInfo], cfg: ClipConfig) -> tuple[list[ClipPlan], list[Rejection]]:
    """Filter segments and choose each clip's frames; reject what cannot fit in its video."""
    plans: list[ClipPlan] = []
    rejections: list[Rejection] = []
    for seg in segments:
        if not selected(seg, cfg):
            continue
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
    """Read and write the frames of all clips of one video (one reader, one seek per clip)."""
    result = ClipResult()
    if not plans:
        return result
    seg = plans[0].segment
    path = find_source(epic_root, seg.participant_id, seg.video_id, cfg.source)
    if path is None:
        where = Path(epic_root) / seg.participant_id / cfg.source
        for p in plans:
            result.rejections.append(Rejection("missing_video", p.clip_id, seg.video_id,
                                               f"{where}: no {seg.video_id} ({cfg.source}) found"))
        return result
    try:
        reader = open_reader(path, cfg.backend, fps=plans[0].info.fps)
    except VideoError as e:
        result.rejections.extend(Rejection("unreadable_video", p.clip_id, seg.video_id, str(e)) for p in plans)
        return result
    try:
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
    finally:
        reader.close()
    return result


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
    result.rows = sort_rows(result.rows)
    return result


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
