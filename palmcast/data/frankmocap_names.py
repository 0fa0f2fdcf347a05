"""FrankMocap's file names, written once for the reader (labels), the writer (smoke world) and the
clip stage's hand-frame lists.

FrankMocap's hand demo names each pickle after its input image,
``<image stem>_prediction_result.pkl`` (upstream ``mocap_utils/demo_utils.py``):

- ``video``: run on a video, the demo numbers the frames it decodes ``00000, 00001, ...``
  (0-based, 5 digits), so EPIC frame N (1-based) is ``{N-1:05d}``;
- ``epic``: run on a folder of EPIC ``rgb_frames`` images, the stem is EPIC's own
  ``frame_{N:010d}`` (1-based).
"""

from __future__ import annotations

import re

from palmcast.errors import PalmcastError

__all__ = ["NAMINGS", "NamingError", "frame_of", "image_name", "naming_of", "pickle_name"]

NAMINGS = ("video", "epic")
PICKLE_SUFFIX = "_prediction_result.pkl"
_PATTERNS = {
    "epic": re.compile(r"^frame_(\d{10})_prediction_result\.pkl$"),
    "video": re.compile(r"^(\d{5,})_prediction_result\.pkl$"),
}


class NamingError(PalmcastError, ValueError):
    """A naming that is neither ``video`` nor ``epic``."""


def _check(naming: str) -> None:
    if naming not in NAMINGS:
        raise NamingError(f"unknown FrankMocap pickle naming {naming!r}; valid: {list(NAMINGS)}")


def image_name(frame: int, naming: str, ext: str = ".jpg") -> str:
    """The input image of EPIC frame ``frame`` (1-based) under ``naming``."""
    _check(naming)
    return f"{frame - 1:05d}{ext}" if naming == "video" else f"frame_{frame:010d}{ext}"


def pickle_name(frame: int, naming: str) -> str:
    """The pickle FrankMocap writes for EPIC frame ``frame``: the image stem + ``_prediction_result.pkl``."""
    return image_name(frame, naming, ext="") + PICKLE_SUFFIX


def naming_of(file_name: str) -> str | None:
    """``video`` or ``epic`` for a pickle file name, None for any other file."""
    for naming, pattern in _PATTERNS.items():
        if pattern.match(file_name):
            return naming
    return None


def frame_of(file_name: str) -> int | None:
    """The 1-based EPIC frame of a pickle file name, None for any other file."""
    for naming, pattern in _PATTERNS.items():
        m = pattern.match(file_name)
        if m:
            return int(m.group(1)) + (1 if naming == "video" else 0)
    return None
