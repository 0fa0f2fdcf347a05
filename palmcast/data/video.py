"""Frame-accurate readers for EPIC-KITCHENS video sources.

All readers take 1-based EPIC frame numbers (frame ``n`` is decoded frame ``n - 1``)
and return RGB ``uint8`` arrays of shape (H, W, 3):

- :class:`AvVideoReader`: MP4 through PyAV; seeks to the keyframe at or before
  the first wanted frame (``seek(pts, backward=True)``) and decodes forward to
  the exact pts, so only a few frames past each keyframe are decoded.
- :class:`Cv2VideoReader`: MP4 through OpenCV (``CAP_PROP_POS_FRAMES``).
- :class:`TarFramesReader`: ``rgb_frames/<video>.tar`` read in place (no
  extraction); a member with an absolute path, ``..`` or a link is refused.
- :class:`FolderFramesReader`: an extracted ``rgb_frames/<video>/`` folder.

Problems are :class:`VideoError` lines naming the file and frame.
"""

from __future__ import annotations

import re
import tarfile
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path, PurePosixPath
from types import TracebackType
from typing import Protocol, Self

import av
import cv2
import numpy as np

from palmcast.errors import PalmcastError

FRAME_NAME = re.compile(r"^frame_(\d{10})\.jpg$")
SOURCES = ("videos", "rgb_frames")
BACKENDS = ("av", "cv2")
VIDEO_EXTENSIONS = (".MP4", ".mp4")
_NONE = -(10**9)  # "nothing decoded since the last seek"


class VideoError(PalmcastError, ValueError):
    """A video or frame source that is missing, unsafe or cannot be decoded."""


class FrameReader(Protocol):
    """Reads frames by 1-based EPIC frame number."""

    path: Path
    num_frames: int

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        """RGB uint8 (H, W, 3) frames, in the order asked."""
        ...

    def close(self) -> None: ...


class _Closing:
    def __enter__(self) -> Self:
        return self

    def __exit__(self, et: type | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()  # type: ignore[attr-defined]

    def _check(self, frames: Sequence[int]) -> None:
        for n in frames:
            if n < 1 or n > self.num_frames:  # type: ignore[attr-defined]
                raise VideoError(
                    f"{self.path}: frame {n} is outside the video (frames 1..{self.num_frames})"  # type: ignore[attr-defined]
                )


def _decode_jpeg(data: bytes, where: str) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise VideoError(f"{where}: not a decodable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # (H, W, 3) RGB


class AvVideoReader(_Closing):
    """PyAV reader with frame-accurate seeking.

    A frame's index is ``round((pts - start) · time_base · rate)``; to reach index
    ``i`` the reader seeks to the keyframe before pts(i) and decodes forward. Runs
    of wanted frames less than ``max_forward`` apart are decoded without reseeking.
    """

    def __init__(self, path: Path, fps: float | None = None, max_forward: int = 90) -> None:
        self.path = Path(path)
        try:
            self._container = av.open(str(self.path))
        except (av.error.FFmpegError, OSError) as e:
            raise VideoError(f"{self.path}: cannot open video ({e})") from None
        if not self._container.streams.video:
            self._container.close()
            raise VideoError(f"{self.path}: has no video stream")
        self._stream = self._container.streams.video[0]
        rate = self._stream.average_rate or self._stream.guessed_rate
        self.container_fps: float | None = float(rate) if rate else None  # checked against video_info (clips.py)
        self.rate = Fraction(rate) if rate else Fraction(fps or 0).limit_denominator(1001)
        if self.rate <= 0:
            raise VideoError(f"{self.path}: frame rate unknown; give fps from video_info")
        self._tb = Fraction(self._stream.time_base)
        self._start = self._stream.start_time or 0
        frames = self._stream.frames
        if not frames and self._stream.duration:
            frames = int(round(self._stream.duration * self._tb * self.rate))
        self.num_frames = int(frames)
        self.max_forward = max_forward
        self._iter = None
        self._last = _NONE  # 0-based index of the last decoded frame

    def _index(self, frame: av.VideoFrame) -> int:
        pts = frame.pts if frame.pts is not None else frame.dts
        return int(round((pts - self._start) * self._tb * self.rate))

    def _seek(self, index: int) -> None:
        pts = self._start + int(round(index / self.rate / self._tb))
        self._container.seek(pts, stream=self._stream, backward=True, any_frame=False)
        self._iter = self._container.decode(self._stream)
        self._last = _NONE

    def _next(self) -> av.VideoFrame | None:
        try:
            return next(self._iter)  # type: ignore[arg-type]
        except StopIteration:
            return None
        except av.error.FFmpegError as e:
            raise VideoError(f"{self.path}: decode error after frame {self._last + 1} ({e})") from None

    def _read_index(self, index: int) -> np.ndarray:
        if self._iter is None or not (self._last < index <= self._last + self.max_forward):
            self._seek(index)
        seek_at, back = index, 0
        while True:
            frame = self._next()
            if frame is None:
                raise VideoError(f"{self.path}: frame {index + 1} could not be decoded (stream ended)")
            got = self._index(frame)
            if got > index and self._last == _NONE:
                # The seek landed past the wanted frame: seek further back and retry.
                if seek_at == 0:
                    raise VideoError(f"{self.path}: frame {index + 1} is missing from the stream")
                back = max(1, 2 * back)
                seek_at = max(0, index - back)
                self._seek(seek_at)
                continue
            self._last = got
            if got == index:
                return frame.to_ndarray(format="rgb24")  # (H, W, 3)
            if got > index:
                raise VideoError(f"{self.path}: frame {index + 1} is missing from the stream")

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        self._check(frames)
        order = sorted(set(frames))
        got = {n: self._read_index(n - 1) for n in order}
        return [got[n] for n in frames]

    def close(self) -> None:
        self._container.close()


class Cv2VideoReader(_Closing):
    """OpenCV reader: ``CAP_PROP_POS_FRAMES`` seeks, ``grab`` for short forward steps."""

    def __init__(self, path: Path, max_forward: int = 90) -> None:
        self.path = Path(path)
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise VideoError(f"{self.path}: cannot open video")
        self.num_frames = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.container_fps: float | None = float(self._cap.get(cv2.CAP_PROP_FPS)) or None
        self.max_forward = max_forward
        self._next_index = 0

    def _read_index(self, index: int) -> np.ndarray:
        if not (self._next_index <= index < self._next_index + self.max_forward):
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
            self._next_index = index
        while self._next_index < index:
            if not self._cap.grab():
                raise VideoError(f"{self.path}: frame {self._next_index + 1} could not be decoded")
            self._next_index += 1
        ok, img = self._cap.read()
        if not ok or img is None:
            raise VideoError(f"{self.path}: frame {index + 1} could not be decoded")
        self._next_index = index + 1
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        self._check(frames)
        got = {n: self._read_index(n - 1) for n in sorted(set(frames))}
        return [got[n] for n in frames]

    def close(self) -> None:
        self._cap.release()


def _safe_member(tar_path: Path, member: tarfile.TarInfo) -> None:
    name = member.name
    parts = PurePosixPath(name).parts
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name) or ".." in parts or "\\" in name:
        raise VideoError(f"{tar_path}: member {name!r} has an absolute path or '..'; archive refused")
    if member.issym() or member.islnk():
        raise VideoError(f"{tar_path}: member {name!r} is a link; archive refused")


class TarFramesReader(_Closing):
    """``frame_%010d.jpg`` members of an (uncompressed or gzipped) tar, read in place."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            self._tar = tarfile.open(self.path, mode="r:*")
            members = self._tar.getmembers()
        except (tarfile.TarError, OSError, EOFError) as e:
            raise VideoError(f"{self.path}: not a readable tar archive ({e})") from None
        self._members: dict[int, tarfile.TarInfo] = {}
        for m in members:
            _safe_member(self.path, m)
            match = FRAME_NAME.match(PurePosixPath(m.name).name)
            if m.isfile() and match:
                self._members[int(match.group(1))] = m
        if not self._members:
            raise VideoError(f"{self.path}: no frame_%010d.jpg members")
        self.num_frames = max(self._members)
        self.container_fps: float | None = None  # frames carry no rate: their count is checked instead
        self.dense = len(self._members) == self.num_frames  # every frame 1..N present (not a partial extraction)

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        self._check(frames)
        out = []
        for n in frames:
            m = self._members.get(n)
            if m is None:
                raise VideoError(f"{self.path}: frame {n} (frame_{n:010d}.jpg) is missing")
            f = self._tar.extractfile(m)
            if f is None:
                raise VideoError(f"{self.path}: member {m.name!r} cannot be read")
            try:
                data = f.read()
            except (tarfile.TarError, OSError, EOFError) as e:
                raise VideoError(f"{self.path}: member {m.name!r} is truncated ({e})") from None
            out.append(_decode_jpeg(data, f"{self.path}:{m.name}"))
        return out

    def close(self) -> None:
        self._tar.close()


class FolderFramesReader(_Closing):
    """An extracted ``rgb_frames/<video>/frame_%010d.jpg`` folder."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        numbers = [int(m.group(1)) for p in self.path.iterdir() if (m := FRAME_NAME.match(p.name))]
        if not numbers:
            raise VideoError(f"{self.path}: no frame_%010d.jpg files")
        self.num_frames = max(numbers)
        self.container_fps: float | None = None
        self.dense = len(set(numbers)) == self.num_frames

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        self._check(frames)
        out = []
        for n in frames:
            p = self.path / f"frame_{n:010d}.jpg"
            if not p.is_file():
                raise VideoError(f"{p}: frame {n} is missing")
            out.append(_decode_jpeg(p.read_bytes(), str(p)))
        return out

    def close(self) -> None:
        pass


def find_source(epic_root: Path, participant_id: str, video_id: str, source: str) -> Path | None:
    """Path of a video's MP4 (``videos``) or its tar/folder (``rgb_frames``), or None if absent."""
    if source not in SOURCES:
        raise VideoError(f"unknown source {source!r}; valid sources: {list(SOURCES)}")
    base = Path(epic_root) / participant_id / source
    if source == "videos":
        for ext in VIDEO_EXTENSIONS:
            if (base / f"{video_id}{ext}").is_file():
                return base / f"{video_id}{ext}"
        return None
    if (base / f"{video_id}.tar").is_file():
        return base / f"{video_id}.tar"
    if (base / video_id).is_dir():
        return base / video_id
    return None


def open_reader(path: Path, backend: str = "av", fps: float | None = None) -> FrameReader:
    """The reader for a source path: MP4 by ``backend`` (``av`` or ``cv2``), tar, or folder."""
    path = Path(path)
    if path.is_dir():
        return FolderFramesReader(path)
    if path.suffix == ".tar" or path.name.endswith((".tar.gz", ".tgz")):
        return TarFramesReader(path)
    if backend == "av":
        return AvVideoReader(path, fps=fps)
    if backend == "cv2":
        return Cv2VideoReader(path)
    raise VideoError(f"unknown video backend {backend!r}; valid backends: {list(BACKENDS)}")
