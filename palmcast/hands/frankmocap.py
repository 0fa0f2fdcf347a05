"""FrankMocap hand-demo pickles (``--save_pred_pkl``): safe loading and lookup by frame.

:class:`RestrictedUnpickler` admits only what the format needs: builtin containers
and scalars (pickle opcodes, no imports), ``collections.OrderedDict`` (upstream's
``save_pred_to_pkl`` pickles its top level as one; it is rebuilt from key/value pairs
only) and numpy arrays, dtypes and scalars. Any other global (``os.system``,
``builtins.eval``, a class) raises :class:`UnsafePickleError` before anything is
constructed, so a malicious file never runs code.

FrankMocap names each pickle after its input image (:mod:`palmcast.data.frankmocap_names`,
shared with the smoke world's writer). :func:`detect_naming` says which naming a
video's folder uses; :func:`pickle_path` maps EPIC frame numbers.
"""

from __future__ import annotations

import collections
import io
import math
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy._core import multiarray as _multiarray
from numpy._core import numeric as _numeric

from palmcast.data.frankmocap_names import NAMINGS, NamingError, naming_of  # noqa: F401 - NAMINGS re-exported
from palmcast.data.frankmocap_names import pickle_name as _pickle_name
from palmcast.errors import PalmcastError

HANDS = ("right_hand", "left_hand")

# A crafted shape (``numpy.ndarray((2**40,), "u1")``) would allocate before any check; real
# FrankMocap arrays are kilobytes (an image crop at most a few MB).
MAX_ARRAY_BYTES = 1 << 30


def _bounded_ndarray(shape: Any, dtype: Any = float, *args: Any, **kwargs: Any) -> np.ndarray:
    """``numpy.ndarray`` as a pickle calls it, refusing arrays over ``MAX_ARRAY_BYTES``
    (also the class ``_bounded_reconstruct`` is handed in a real pickle)."""
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    if all(isinstance(d, int) for d in dims):
        size = math.prod(max(d, 0) for d in dims) * np.dtype(dtype).itemsize
        if size > MAX_ARRAY_BYTES:
            raise ValueError(f"an array of shape {dims} ({size} bytes) exceeds the {MAX_ARRAY_BYTES}-byte bound")
    return np.ndarray(shape, dtype, *args, **kwargs)


def _plain_dtype(*args: Any) -> np.dtype:
    """``numpy.dtype`` as a pickle calls it, refusing object dtypes: an object array's
    ``__setstate__`` allocates its shape before checking the data (a second bomb)."""
    d = np.dtype(*args)
    if d.hasobject:
        raise ValueError("object arrays are not part of the format")
    return d


def _bounded_reconstruct(subtype: Any, shape: Any, dtype: Any) -> np.ndarray:
    if subtype is not _bounded_ndarray:
        raise ValueError(f"_reconstruct of {subtype!r}: only numpy.ndarray is part of the format")
    return _bounded_ndarray(shape, dtype)


# (module, name) -> object: every global a FrankMocap pickle may reference.
_ALLOWED: dict[tuple[str, str], Any] = {}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_mod, "_reconstruct")] = _bounded_reconstruct
    _ALLOWED[(_mod, "scalar")] = _multiarray.scalar
for _mod in ("numpy.core.numeric", "numpy._core.numeric"):
    _ALLOWED[(_mod, "_frombuffer")] = _numeric._frombuffer
_ALLOWED[("numpy", "ndarray")] = _bounded_ndarray
_ALLOWED[("numpy", "dtype")] = _plain_dtype
_ALLOWED[("_codecs", "encode")] = __import__("_codecs").encode  # protocol-2 bytes
_ALLOWED[("collections", "OrderedDict")] = collections.OrderedDict  # upstream's top level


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
                "(ordered) dicts, lists, strings, numbers, None and numpy arrays"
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
    except MemoryError:
        raise FrankMocapError(f"{path}: corrupt pickle ({_overlong(data)})") from None


def _overlong(data: bytes) -> str:
    """Which opcode of ``data`` declares more bytes than the file holds, in words.

    The C unpickler allocates a BINBYTES8 or BYTEARRAY8 (8-byte length) before reading it,
    so a declared 2**40 bytes is a ``MemoryError``, not a truncated pickle; a declared length
    that can be allocated fails as truncated when the read comes up short. Only after a
    ``MemoryError`` are the opcodes walked (in Python, so not for every pickle), to name it."""
    import pickletools

    try:
        for op, _arg, _pos in pickletools.genops(io.BytesIO(data)):
            if op.name == "STOP":
                break
    except ValueError as e:  # e.g. "expected 1099511627776 bytes in a bytes8, but only 3 remain"
        return f"an opcode declares more bytes than the file's {len(data)}: {e}"
    return f"an opcode declares more memory than can be allocated (the file holds {len(data)} bytes)"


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
    if first is None:  # upstream's save_pred_to_pkl writes None for a frame without hand boxes
        return FrameHands(right=None, left=None)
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
        naming = naming_of(p.name)
        if naming is not None:
            found.add(naming)
        if len(found) == 2:
            raise FrankMocapError(
                f"{mocap_dir}: mixes video-frame (00000_...) and EPIC (frame_0000000001_...) pickle names; "
                "keep one FrankMocap run per video"
            )
    return found.pop() if found else None


def pickle_name(frame: int, naming: str) -> str:
    """File name of EPIC frame ``frame`` (1-based) under ``naming``."""
    try:
        return _pickle_name(frame, naming)
    except NamingError as e:
        raise FrankMocapError(str(e)) from None


def mocap_dir(root: Path, video_id: str) -> Path:
    """``<root>/<video_id>/mocap``."""
    return Path(root) / video_id / "mocap"


def pickle_path(root: Path, video_id: str, frame: int, naming: str) -> Path:
    """Path of EPIC frame ``frame``'s pickle for a video."""
    return mocap_dir(root, video_id) / pickle_name(frame, naming)
