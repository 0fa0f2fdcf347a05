"""Camera intrinsics from many board views (``cv2.calibrateCamera``).

Pinhole model with OpenCV's distortion: a camera-frame point (X, Y, Z) maps to
``u = fx·x_d + cx``, ``v = fy·y_d + cy`` where ``(x_d, y_d)`` is the distorted
``(X/Z, Y/Z)``. The reported RMS is OpenCV's: the root mean square over all
corners of all views of the reprojection distance in pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from palmcast.calibration.charuco import Detection
from palmcast.calibration.errors import BoardDetectionError, CalibrationInputError

# Which distortion terms are estimated; the others are held at zero.
DISTORTION_MODELS = {
    "none": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "radial2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "opencv5": 0,
}


@dataclass(frozen=True)
class Intrinsics:
    """Result of an intrinsic calibration."""

    K: np.ndarray  # (3, 3) float64
    dist: np.ndarray  # (5,) float64: k1, k2, p1, p2, k3
    image_size: tuple[int, int]  # (width, height)
    rms_px: float  # RMS reprojection error over all corners
    per_view_rms_px: np.ndarray  # (V,) RMS per view
    num_views: int
    num_corners: int


def calibrate_intrinsics(
    detections: Sequence[Detection],
    image_size: tuple[int, int],
    distortion: str = "radial2",
    min_views: int = 4,
) -> Intrinsics:
    """Estimate K and distortion from board detections in ``min_views`` or more views.

    ``image_size`` is ``(width, height)``. Views with fewer than 6 corners carry
    too little to constrain a homography and are an error upstream (detector).
    """
    if distortion not in DISTORTION_MODELS:
        raise CalibrationInputError(
            f"unknown distortion model {distortion!r}; valid: {', '.join(DISTORTION_MODELS)}"
        )
    if len(detections) < min_views:
        raise BoardDetectionError(
            f"intrinsics: the board was found in {len(detections)} views, need at least {min_views}"
        )
    obj = [d.object_points.reshape(-1, 1, 3) for d in detections]
    img = [d.image_points.reshape(-1, 1, 2) for d in detections]
    flags = DISTORTION_MODELS[distortion]
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, image_size, None, None, flags=flags)
    per_view = np.empty(len(detections))
    for i, d in enumerate(detections):
        proj, _ = cv2.projectPoints(d.object_points, rvecs[i], tvecs[i], K, dist)
        residual = proj.reshape(-1, 2) - d.image_points  # (N, 2)
        per_view[i] = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return Intrinsics(
        K=np.asarray(K, dtype=np.float64),
        dist=np.asarray(dist, dtype=np.float64).reshape(-1)[:5],
        image_size=(int(image_size[0]), int(image_size[1])),
        rms_px=float(rms),
        per_view_rms_px=per_view,
        num_views=len(detections),
        num_corners=int(sum(len(d.ids) for d in detections)),
    )


def pinhole_matrix(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """The true K of a MuJoCo camera: ``fy = (H/2)/tan(fovy/2)``, ``fx = fy``,
    ``cx = (W−1)/2``, ``cy = (H−1)/2``."""
    fy = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[fy, 0.0, (width - 1) / 2.0], [0.0, fy, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def intrinsics_error(K: np.ndarray, K_true: np.ndarray) -> dict[str, float]:
    """Relative errors of fx, fy, cx, cy against a reference K (fractions, not %)."""
    return {
        "fx": abs(K[0, 0] - K_true[0, 0]) / K_true[0, 0],
        "fy": abs(K[1, 1] - K_true[1, 1]) / K_true[1, 1],
        "cx": abs(K[0, 2] - K_true[0, 2]) / K_true[0, 2],
        "cy": abs(K[1, 2] - K_true[1, 2]) / K_true[1, 2],
    }
