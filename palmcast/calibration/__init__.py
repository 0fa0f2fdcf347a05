"""Camera calibration that gates the robot trials.

A ChArUco board (`charuco`) is seen at many poses for the intrinsics
(`intrinsics`, ``cv2.calibrateCamera``) and at known poses in the robot base
frame for the camera-to-base transform (`extrinsics`, solvePnP cross-checked
with pycolmap); the table's depth is back-projected against its known height
(`table_plane`); `gate` bounds every figure. `procedure` runs the whole path on
a `BoardCapture`, rendered in MuJoCo (`board_scene`) or read from a folder of
real images (`real_images`). Trials read the result with `load_calibration`.
"""

from palmcast.calibration.board_scene import (
    BoardRenderer,
    CameraRig,
    add_board,
    add_camera,
    known_board_poses,
    minimal_scene,
    sample_view_poses,
    simulate_capture,
)
from palmcast.calibration.charuco import BoardDetector, BoardSpec, Detection, board_image
from palmcast.calibration.errors import (
    BoardDetectionError,
    CalibrationError,
    CalibrationGateError,
    CalibrationInputError,
)
from palmcast.calibration.extrinsics import (
    BoardObservation,
    colmap_camera_to_base,
    estimate_camera_to_base,
    invert_transform,
    pose_difference,
)
from palmcast.calibration.gate import GateResult, Thresholds, enforce, evaluate
from palmcast.calibration.intrinsics import Intrinsics, calibrate_intrinsics, pinhole_matrix
from palmcast.calibration.procedure import (
    BoardCapture,
    Calibration,
    KnownBoardView,
    Settings,
    TableView,
    calibrate,
    load_calibration,
    truth_figures,
    verify,
)
from palmcast.calibration.real_images import load_capture, read_board_spec, write_capture
from palmcast.calibration.simulated import SimConfig, SimOutcome, calibrate_in_simulation
from palmcast.calibration.table_plane import TablePlaneCheck, check_table_plane

__all__ = [
    "BoardCapture",
    "BoardDetectionError",
    "BoardDetector",
    "BoardObservation",
    "BoardRenderer",
    "BoardSpec",
    "Calibration",
    "CalibrationError",
    "CalibrationGateError",
    "CalibrationInputError",
    "CameraRig",
    "Detection",
    "GateResult",
    "Intrinsics",
    "KnownBoardView",
    "Settings",
    "SimConfig",
    "SimOutcome",
    "TablePlaneCheck",
    "TableView",
    "Thresholds",
    "add_board",
    "add_camera",
    "board_image",
    "calibrate",
    "calibrate_in_simulation",
    "calibrate_intrinsics",
    "check_table_plane",
    "colmap_camera_to_base",
    "enforce",
    "estimate_camera_to_base",
    "evaluate",
    "invert_transform",
    "known_board_poses",
    "load_calibration",
    "load_capture",
    "read_board_spec",
    "write_capture",
    "minimal_scene",
    "pinhole_matrix",
    "pose_difference",
    "sample_view_poses",
    "simulate_capture",
    "truth_figures",
    "verify",
]
