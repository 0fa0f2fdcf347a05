"""FrankMocap hand-demo pickles (``--save_pred_pkl``): safe loading and lookup by frame.

:class:`RestrictedUnpickler` admits only what the format needs: builtin containers
and scalars (pickle opcodes, no imports) and numpy arrays, dtypes and scalars. Any
other global (``os.system``, ``builtins.eval``, a class) raises
:class:`UnsafePickleError` before anything is constructed, so a malicious file
never runs code.

FrankMocap names each pickle after its input image: run on a video the frames are
``00000, 00001, ...`` (0-based, EPIC frame N = ``{N-1:05d}``); run on EPIC's
``rgb_frames`` they are ``frame_0000000001, ...`` (1-based). :func:`detect_naming`
says which a video's folder uses; :func:`pickle_path` maps EPIC frame numbers.
"""

from __future__ import annotations

import io
import math
import pickle
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy._core import multiarray as _multiarray
from numpy._core import numeric as _numeric

from palmcast.errors import PalmcastError

NAMINGS = ("video", "epic")
HANDS = ("right_hand", "left_hand")
_VIDEO_NAME = re.compile(r"^(\d{5,})_prediction_result\.pkl$")
_EPIC_NAME = re.compile(r"^frame_(\d{10})_prediction_result\.pkl$")

# (module, name) -> object: every global a FrankMocap pickle may reference.
_ALLOWED: dict[tuple[str, str], Any] = {}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_mod, "_reconstruct")] = _multiarray._reconstruct
    _ALLOWED[(_mod, "scalar")] = _multiarray.scalar
for _mod in ("numpy.core.numeric", "numpy._core.numeric"):
    _ALLOWED[(_mod, "_frombuffer")] = _numeric._frombuffer
_ALLOWED[("numpy", "ndarray")] = np.ndarray
_ALLOWED[("numpy", "dtype")] = np.dtype
_ALLOWED[("_codecs", "encode")] = __import__("_codecs").encode  # protocol-2 bytes


class FrankMocapError(PalmcastError, ValueError):
    """A FrankMocap output that is missing, truncated or violates the format."""


class UnsafePickleError(FrankMocapError):
    """A pickle that tries to construct something the format never contains."""


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler whose ``find_class`` resolves only the allow-listed numpy globals."""

    def __init__(self, file: io.BufferedIOBase, source: str) -> None:
        super().__init__(file)
        self.source = source

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                f"{self.source}: refuses to load global {module}.{name}; a FrankMocap pickle holds only "
                "dicts, lists, strings, numbers, None and numpy arrays"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self.source}: persistent ids are not part of the format")


def safe_load(path: Path) -> Any:
    """Load a pickle through :class:`RestrictedUnpickler`; one error line on any failure."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FrankMocapError(f"{path}: cannot read ({e.strerror})") from None
    try:
        return RestrictedUnpickler(io.BytesIO(data), str(path)).load()
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError, KeyError, AttributeError) as e:
        raise FrankMocapError(f"{path}: truncated or corrupt pickle ({type(e).__name__}: {e})") from None


@dataclass(frozen=True)
class HandObservation:
    """One detected hand, the fields the palm pose needs (docs/formats.md)."""

    camera: np.ndarray  # (3,) weak perspective (s, tx, ty)
    joints_img: np.ndarray  # (21, 3) x, y in original-image pixels
    global_orient: np.ndarray  # (3,) axis-angle, image frame (x right, y down)
    bbox_top_left: np.ndarray  # (2,) crop top-left in pixels
    bbox_scale_ratio: float  # 224 / crop side in pixels
    joints_smpl: np.ndarray | None = None  # (21, 3) metres, origin at joint 5

    @property
    def crop(self) -> float:
        """Side of the detector crop in image pixels: 224 / ratio."""
        return 224.0 / self.bbox_scale_ratio


@dataclass(frozen=True)
class FrameHands:
    """Both hands of one frame; an undetected hand is None."""

    right: HandObservation | None
    left: HandObservation | None

    def hand(self, which: str) -> HandObservation | None:
        return self.right if which == "right" else self.left


def _array(hand: dict, key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    if key not in hand:
        raise FrankMocapError(f"{where}: missing key {key!r}")
    value = hand[key]
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
        raise FrankMocapError(f"{where}[{key!r}]: expected a numeric numpy array, got {type(value).__name__}")
    if value.shape != shape:
        raise FrankMocapError(f"{where}[{key!r}]: shape {value.shape}, expected {shape}")
    arr = value.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise FrankMocapError(f"{where}[{key!r}]: contains NaN or infinite values")
    return arr


def _hand(hand: Any, where: str) -> HandObservation | None:
    if hand is None or (isinstance(hand, dict) and not hand):
        return None  # FrankMocap writes {} for an undetected hand
    if not isinstance(hand, dict):
        raise FrankMocapError(f"{where}: expected a dict, got {type(hand).__name__}")
    ratio = hand.get("bbox_scale_ratio")
    if isinstance(ratio, np.ndarray) and ratio.size == 1:
        ratio = ratio.reshape(()).item()
    if isinstance(ratio, bool) or not isinstance(ratio, int | float | np.floating | np.integer):
        raise FrankMocapError(f"{where}['bbox_scale_ratio']: expected a number, got {type(ratio).__name__}")
    ratio = float(ratio)
    if not (math.isfinite(ratio) and ratio > 0):
        raise FrankMocapError(f"{where}['bbox_scale_ratio']={ratio}: must be a positive finite number")
    camera = _array(hand, "pred_camera", (3,), where)
    if camera[0] <= 0:
        raise FrankMocapError(f"{where}['pred_camera']: scale s={camera[0]:g} must be positive")
    smpl = _array(hand, "pred_joints_smpl", (21, 3), where) if "pred_joints_smpl" in hand else None
    return HandObservation(
        camera=camera,
        joints_img=_array(hand, "pred_joints_img", (21, 3), where),
        global_orient=_array(hand, "pred_hand_pose", (1, 48), where)[0, :3],
        bbox_top_left=_array(hand, "bbox_top_left", (2,), where),
        bbox_scale_ratio=ratio,
        joints_smpl=smpl,
    )


def parse_prediction(obj: Any, source: str) -> FrameHands:
    """Validate a loaded hand-demo dict and extract both hands."""
    if not isinstance(obj, dict):
        raise FrankMocapError(f"{source}: top level is {type(obj).__name__}, expected a dict")
    outputs = obj.get("pred_output_list")
    if not isinstance(outputs, list) or not outputs:
        raise FrankMocapError(f"{source}: 'pred_output_list' must be a non-empty list, got {type(outputs).__name__}")
    first = outputs[0]
    if not isinstance(first, dict) or not set(HANDS) <= set(first):
        raise FrankMocapError(f"{source}: pred_output_list[0] must be a dict with keys {list(HANDS)}")
    right = _hand(first["right_hand"], f"{source}: pred_output_list[0]['right_hand']")
    left = _hand(first["left_hand"], f"{source}: pred_output_list[0]['left_hand']")
    return FrameHands(right=right, left=left)


def load_prediction(path: Path) -> FrameHands:
    """Load one ``*_prediction_result.pkl`` safely and validate it."""
    return parse_prediction(safe_load(path), str(path))


def detect_naming(mocap_dir: Path) -> str | None:
    """``video`` or ``epic`` from the pickle names in ``<video_id>/mocap``; None if it holds none."""
    mocap_dir = Path(mocap_dir)
    if not mocap_dir.is_dir():
        return None
    found = set()
    for p in mocap_dir.iterdir():
        if _EPIC_NAME.match(p.name):
            found.add("epic")
        elif _VIDEO_NAME.match(p.name):
            found.add("video")
        if len(found) == 2:
            raise FrankMocapError(
                f"{mocap_dir}: mixes video-frame (00000_...) and EPIC (frame_0000000001_...) pickle names; "
                "keep one FrankMocap run per video"
            )
    return found.pop() if found else None


def pickle_name(frame: int, naming: str) -> str:
    """File name of EPIC frame ``frame`` (1-based) under ``naming``."""
    if naming == "video":
        return f"{frame - 1:05d}_prediction_result.pkl"
    if naming == "epic":
        return f"frame_{frame:010d}_prediction_result.pkl"
    raise FrankMocapError(f"unknown pickle naming {naming!r}; valid: {list(NAMINGS)}")


def mocap_dir(root: Path, video_id: str) -> Path:
    """``<root>/<video_id>/mocap``."""
    return Path(root) / video_id / "mocap"


def pickle_path(root: Path, video_id: str, frame: int, naming: str) -> Path:
    """Path of EPIC frame ``frame``'s pickle for a video."""
    return mocap_dir(root, video_id) / pickle_name(frame, naming)
