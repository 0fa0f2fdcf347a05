"""The calibration procedure on a capture of board images, from simulation or a real camera.

One path for both: a `BoardCapture` holds views of the board at arbitrary
poses (for the intrinsics), views of the board at known poses in the robot
base frame (for the extrinsics) and optionally a depth image of the table with
a mask of table pixels. `calibrate` turns a capture into a `Calibration` with
all its figures; `verify` checks a stored calibration against a fresh capture
(has the camera moved since?).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from palmcast.calibration.charuco import BoardDetector, BoardSpec
from palmcast.calibration.errors import BoardDetectionError, CalibrationInputError
from palmcast.calibration.extrinsics import (
    BoardObservation,
    colmap_camera_to_base,
    estimate_camera_to_base,
    pose_difference,
    reprojection_rms,
)
from palmcast.calibration.intrinsics import calibrate_intrinsics, intrinsics_error
from palmcast.calibration.table_plane import check_table_plane
from palmcast.config import build

FORMAT_VERSION = 1


@dataclass(frozen=True)
class KnownBoardView:
    """An image of the board lying at a known pose ``T_base_board`` (4, 4)."""

    name: str
    image: np.ndarray  # (H, W, 3) or (H, W) uint8
    T_base_board: np.ndarray  # (4, 4)


@dataclass(frozen=True)
class TableView:
    """Metric z-depth (H, W) of the scene without the board, and a mask of table pixels."""

    depth: np.ndarray  # (H, W) float32, metres
    mask: np.ndarray  # (H, W) bool
    table_height: float = 0.0  # table top in the base frame (m)


@dataclass(frozen=True)
class BoardCapture:
    """Everything one calibration needs; ``image_size`` is (width, height)."""

    image_size: tuple[int, int]
    views: list[tuple[str, np.ndarray]] = field(default_factory=list)
    known: list[KnownBoardView] = field(default_factory=list)
    table: TableView | None = None

    def check_sizes(self) -> None:
        """Every image and the depth must be ``image_size``; the error names the first that is not."""
        w, h = self.image_size
        named = [(n, im) for n, im in self.views] + [(k.name, k.image) for k in self.known]
        if self.table is not None:
            named += [("table depth", self.table.depth), ("table mask", self.table.mask)]
        for name, image in named:
            if image.shape[:2] != (h, w):
                raise CalibrationInputError(
                    f"{name}: image is {image.shape[1]}x{image.shape[0]}, expected {w}x{h}"
                )


@dataclass(frozen=True)
class Settings:
    """Knobs of the procedure (all have working defaults)."""

    distortion: str = "radial2"  # intrinsics.DISTORTION_MODELS
    min_corners: int = 6  # per image
    min_views: int = 6  # intrinsic views with the board found
    colmap_max_error_px: float = 2.0
    seed: int = 0  # pycolmap's RANSAC
    table_stride: int = 2

    @classmethod
    def from_dict(cls, values: dict, where: str = "settings") -> Settings:
        """From params found at parameter path ``where``; unknown keys are an error that lists the valid ones."""
        return build(cls, values, where, CalibrationInputError)


@dataclass
class Calibration:
    """A calibrated camera: K, distortion, camera-to-base (OpenCV axes) and its figures."""

    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,)
    T_base_cam: np.ndarray  # (4, 4)
    image_size: tuple[int, int]  # (width, height)
    board: BoardSpec
    figures: dict[str, float] = field(default_factory=dict)  # gated
    details: dict = field(default_factory=dict)  # informative, not gated

    def to_json(self) -> dict:
        """Plain JSON types (matrices as nested lists)."""
        return {
            "format_version": FORMAT_VERSION,
            "camera_frame": "opencv (x right, y down, z forward)",
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "camera_to_base": self.T_base_cam.tolist(),
            "board": self.board.to_dict(),
            "figures": {k: float(v) for k, v in sorted(self.figures.items())},
            "details": self.details,
        }

    @classmethod
    def from_json(cls, data: dict, where: str = "calibration.json") -> Calibration:
        """Inverse of `to_json`; a missing key or a wrong shape is one clear error."""
        try:
            K = np.asarray(data["K"], dtype=np.float64)
            dist = np.asarray(data["dist"], dtype=np.float64)
            T = np.asarray(data["camera_to_base"], dtype=np.float64)
            size = tuple(int(v) for v in data["image_size"])
            board = BoardSpec.from_dict(data["board"])
        except KeyError as exc:
            raise CalibrationInputError(f"{where}: missing key {exc.args[0]!r}") from None
        if K.shape != (3, 3) or T.shape != (4, 4) or dist.ndim != 1 or len(size) != 2:
            raise CalibrationInputError(
                f"{where}: need K 3x3, camera_to_base 4x4, dist a list, image_size [w, h]"
            )
        return cls(K, dist, T, (size[0], size[1]), board, dict(data.get("figures", {})),
                   dict(data.get("details", {})))

    def save(self, path: Path, extra: dict | None = None) -> None:
        """Write JSON (sorted keys, so equal calibrations give equal bytes)."""
        payload = self.to_json() | (extra or {})
        Path(path).write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")


def load_calibration(path: Path) -> Calibration:
    """Read a `calibration.json` written by the calibrate stage."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationInputError(f"{path}: calibration file not found")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationInputError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    return Calibration.from_json(data, where=str(path))


def _observations(capture: BoardCapture, detector: BoardDetector) -> list[BoardObservation]:
    if not capture.known:
        raise CalibrationInputError("capture: no image of the board at a known pose")
    return [BoardObservation(detector.require(k.image, k.name), np.asarray(k.T_base_board))
            for k in capture.known]


def calibrate(capture: BoardCapture, board: BoardSpec, settings: Settings = Settings()) -> Calibration:
    """Intrinsics from ``capture.views``, extrinsics from ``capture.known``, table check.

    Figures: ``intrinsics_rms_px``, ``extrinsics_rms_px``, ``cross_check_position_m``,
    ``cross_check_rotation_deg`` and, with a table view, ``table_offset_m``, ``table_tilt_deg``.
    """
    capture.check_sizes()
    detector = BoardDetector(board, settings.min_corners)
    found = [(name, detector.detect(image)) for name, image in capture.views]
    detections = [d for _, d in found if d is not None]
    missed = [name for name, d in found if d is None]
    if len(detections) < settings.min_views:
        raise BoardDetectionError(
            f"intrinsics: the board was found in {len(detections)} of {len(capture.views)} views, "
            f"need at least {settings.min_views} (views without it: {missed[:5]})"
        )
    intr = calibrate_intrinsics(detections, capture.image_size, settings.distortion,
                                settings.min_views)
    observations = _observations(capture, detector)
    ext = estimate_camera_to_base(observations, intr.K, intr.dist)
    T_colmap, inliers = colmap_camera_to_base(observations, intr.K, intr.dist, capture.image_size,
                                              settings.colmap_max_error_px, settings.seed)
    cc_pos, cc_rot = pose_difference(ext.T_base_cam, T_colmap)
    figures = {
        "intrinsics_rms_px": intr.rms_px,
        "extrinsics_rms_px": ext.reprojection_rms_px,
        "cross_check_position_m": cc_pos,
        "cross_check_rotation_deg": cc_rot,
    }
    details: dict = {
        "views": len(capture.views),
        "views_with_board": len(detections),
        "views_without_board": missed,
        "intrinsic_corners": intr.num_corners,
        "per_view_rms_px": [float(v) for v in intr.per_view_rms_px],
        "known_boards": [k.name for k in capture.known],
        "extrinsic_corners": ext.num_points,
        "colmap_inliers": inliers,
        "colmap_camera_to_base": T_colmap.tolist(),
        "distortion_model": settings.distortion,
    }
    if capture.table is not None:
        table = check_table_plane(capture.table.depth, capture.table.mask, intr.K, intr.dist,
                                  ext.T_base_cam, capture.table.table_height,
                                  stride=settings.table_stride)
        figures["table_offset_m"] = table.offset_m
        figures["table_tilt_deg"] = table.tilt_deg
        details["table_rms_m"] = table.rms_m
        details["table_points"] = table.num_points
        details["table_height_m"] = capture.table.table_height
    return Calibration(intr.K, intr.dist, ext.T_base_cam, capture.image_size, board, figures, details)


def verify(calibration: Calibration, capture: BoardCapture,
           settings: Settings = Settings()) -> dict[str, float]:
    """Figures of a stored calibration on a fresh capture of the known boards (and table).

    ``verify_rms_px``: known corners projected through the stored K and pose vs
    the fresh detections; ``verify_position_m``/``verify_rotation_deg``: the
    stored pose vs a fresh PnP with the stored K; ``verify_table_*``: the table
    check with the stored calibration on the fresh depth.
    """
    if tuple(capture.image_size) != tuple(calibration.image_size):
        raise CalibrationInputError(
            f"verify: capture is {capture.image_size[0]}x{capture.image_size[1]}, the calibration "
            f"{calibration.image_size[0]}x{calibration.image_size[1]}"
        )
    capture.check_sizes()
    detector = BoardDetector(calibration.board, settings.min_corners)
    observations = _observations(capture, detector)
    fresh = estimate_camera_to_base(observations, calibration.K, calibration.dist)
    position, rotation = pose_difference(calibration.T_base_cam, fresh.T_base_cam)
    figures = {
        "verify_rms_px": reprojection_rms(calibration.T_base_cam, calibration.K, calibration.dist,
                                          observations),
        "verify_position_m": position,
        "verify_rotation_deg": rotation,
    }
    if capture.table is not None:
        table = check_table_plane(capture.table.depth, capture.table.mask, calibration.K,
                                  calibration.dist, calibration.T_base_cam,
                                  capture.table.table_height, stride=settings.table_stride)
        figures["verify_table_offset_m"] = table.offset_m
        figures["verify_table_tilt_deg"] = table.tilt_deg
    return figures


def truth_figures(calibration: Calibration, K_true: np.ndarray,
                  T_base_cam_true: np.ndarray) -> dict[str, float]:
    """Simulation only: errors against the true camera (``truth_*`` figures)."""
    position, rotation = pose_difference(calibration.T_base_cam, T_base_cam_true)
    rel = intrinsics_error(calibration.K, K_true)
    return {
        "truth_position_m": position,
        "truth_rotation_deg": rotation,
        "truth_focal_rel": max(rel["fx"], rel["fy"]),
    }
