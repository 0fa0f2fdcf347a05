"""Check a calibration against the table: back-project table depth into the base frame.

A table pixel (u, v) with metric z-depth Z back-projects to the camera-frame
point ``Z · (x, y, 1)`` where ``(x, y)`` is the undistorted normalised
coordinate of the pixel, and to the base frame through ``T_base_cam``. With a
correct calibration the points lie on the plane ``z = table_height``. Two
figures come out:

- offset: ``median(z_i) − table_height`` (metres; a camera that sits higher or
  lower than calibrated shifts it one for one);
- tilt: the angle between the normal of the least-squares plane through the
  points (smallest singular vector of the centred points) and the base +z
  (degrees; a camera turned after calibration tilts it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from palmcast.calibration.errors import CalibrationInputError
from palmcast.calibration.extrinsics import apply_transform


@dataclass(frozen=True)
class TablePlaneCheck:
    """How far the back-projected table is from the known table plane."""

    offset_m: float  # median base-frame height minus the known table height
    rms_m: float  # RMS of (z − table_height)
    tilt_deg: float  # angle between the fitted plane's normal and base +z
    num_points: int


def back_project(depth: np.ndarray, mask: np.ndarray, K: np.ndarray, dist: np.ndarray,
                 stride: int = 2) -> np.ndarray:
    """Camera-frame points (N, 3) of the masked pixels with finite, positive depth.

    Every ``stride``-th pixel in each direction is used (deterministic thinning).
    """
    if depth.shape != mask.shape:
        raise CalibrationInputError(
            f"table plane: depth {depth.shape} and mask {mask.shape} differ in size"
        )
    sub = np.zeros_like(mask, dtype=bool)
    sub[::stride, ::stride] = True
    keep = mask.astype(bool) & sub & np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(keep)  # (N,), (N,)
    z = depth[v, u].astype(np.float64)  # (N,)
    pixels = np.stack([u, v], axis=1).astype(np.float64).reshape(-1, 1, 2)
    normalised = cv2.undistortPoints(pixels, K, dist).reshape(-1, 2)  # (N, 2)
    return np.concatenate([normalised * z[:, None], z[:, None]], axis=1)  # (N, 3)


def check_table_plane(depth: np.ndarray, mask: np.ndarray, K: np.ndarray, dist: np.ndarray,
                      T_base_cam: np.ndarray, table_height: float = 0.0,
                      min_points: int = 100, stride: int = 2) -> TablePlaneCheck:
    """Compare back-projected table pixels with the plane ``z = table_height`` (base frame)."""
    points_cam = back_project(depth, mask, K, dist, stride)
    if len(points_cam) < min_points:
        raise CalibrationInputError(
            f"table plane: {len(points_cam)} table pixels with depth, need at least {min_points}; "
            "is the table in view and the mask right?"
        )
    points = apply_transform(T_base_cam, points_cam)  # (N, 3) base frame
    height = points[:, 2] - table_height  # (N,)
    centred = points - points.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][2]  # (3,)
    tilt = float(np.degrees(np.arccos(min(1.0, abs(float(normal[2]))))))
    return TablePlaneCheck(
        offset_m=float(np.median(height)),
        rms_m=float(np.sqrt(np.mean(height**2))),
        tilt_deg=tilt,
        num_points=int(len(points)),
    )
