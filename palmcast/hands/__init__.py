"""Hand labels: FrankMocap outputs -> palm trajectories h_1..h_T (docs/formats.md)."""

from palmcast.hands.frankmocap import (
    FrameHands,
    FrankMocapError,
    HandObservation,
    RestrictedUnpickler,
    UnsafePickleError,
    detect_naming,
    load_prediction,
    pickle_path,
    safe_load,
)
from palmcast.hands.labels import (
    LabelConfig,
    LabelError,
    LabelSet,
    label_clip,
    label_clips,
    quality,
    read_index,
)
from palmcast.hands.palm_pose import PALM_JOINTS, mirror_pose, palm_centre_px, palm_pose
from palmcast.hands.trajectories import Track, TrajectoryConfig, TrajectoryError, build_track

__all__ = [
    "PALM_JOINTS",
    "FrameHands",
    "FrankMocapError",
    "HandObservation",
    "LabelConfig",
    "LabelError",
    "LabelSet",
    "RestrictedUnpickler",
    "Track",
    "TrajectoryConfig",
    "TrajectoryError",
    "UnsafePickleError",
    "build_track",
    "detect_naming",
    "label_clip",
    "label_clips",
    "load_prediction",
    "mirror_pose",
    "palm_centre_px",
    "palm_pose",
    "pickle_path",
    "quality",
    "read_index",
    "safe_load",
]
