"""Camera-to-base transform from boards at known poses in the robot base frame.

Notation: ``T_a_b`` is the 4×4 rigid transform taking coordinates in frame b
to frame a, ``p_a = T_a_b · p_b``. Camera frames are OpenCV's (x right, y
down, z forward). A board lying at a known pose gives base-frame points
``P_base = T_base_board · P_board``; PnP finds ``T_cam_base`` minimising the
reprojection error ``Σ ‖π(K, T_cam_base · P_base) − u‖²`` and the result is
``T_base_cam = T_cam_base⁻¹``.

The cross-check solves the same problem with COLMAP's LO-RANSAC + refinement
(pycolmap). COLMAP puts the centre of the top-left pixel at (0.5, 0.5) where
OpenCV puts it at (0, 0), so pixels and the principal point are shifted by
+0.5 before they are handed over.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from palmcast.calibration.charuco import Detection
from palmcast.calibration.errors import BoardDetectionError, CalibrationError

COLMAP_PIXEL_OFFSET = 0.5


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4×4 transform from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """``T⁻¹`` of a rigid transform: ``[Rᵀ, −Rᵀt]``."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``T · p`` for (N, 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


def pose_difference(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Distance between two poses of the same frame: (translation metres, rotation degrees).

    The angle is that of ``R_aᵀ R_b``: ``θ = arccos((tr − 1)/2)``.
    """
    translation = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    R = T_a[:3, :3].T @ T_b[:3, :3]
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return translation, float(np.degrees(np.arccos(cos)))


@dataclass(frozen=True)
class BoardObservation:
    """A board seen in one image, lying at a known pose ``T_base_board``."""

    detection: Detection
    T_base_board: np.ndarray  # (4, 4)

    def base_points(self) -> np.ndarray:
        """The detected corners in the base frame, (N, 3) float64."""
        return apply_transform(self.T_base_board, self.detection.object_points.astype(np.float64))


@dataclass(frozen=True)
class Extrinsics:
    """A camera pose estimate and how well it explains the corners."""

    T_base_cam: np.ndarray  # (4, 4)
    reprojection_rms_px: float
    num_points: int


def _stack(observations: Sequence[BoardObservation]) -> tuple[np.ndarray, np.ndarray]:
    if not observations:
        raise BoardDetectionError("extrinsics: no board observation at a known pose")
    points3d = np.concatenate([o.base_points() for o in observations])  # (N, 3)
    points2d = np.concatenate([o.detection.image_points for o in observations]).astype(np.float64)
    return points3d, points2d


def reprojection_rms(
    T_base_cam: np.ndarray, K: np.ndarray, dist: np.ndarray, observations: Sequence[BoardObservation]
) -> float:
    """RMS pixel distance between detected corners and base-frame corners projected
    through ``K``, ``dist`` and the camera pose ``T_base_cam``."""
    points3d, points2d = _stack(observations)
    T_cam_base = invert_transform(T_base_cam)
    rvec, _ = cv2.Rodrigues(T_cam_base[:3, :3])
    proj, _ = cv2.projectPoints(points3d, rvec, T_cam_base[:3, 3], K, dist)
    residual = proj.reshape(-1, 2) - points2d  # (N, 2)
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))


def estimate_camera_to_base(
    observations: Sequence[BoardObservation], K: np.ndarray, dist: np.ndarray
) -> Extrinsics:
    """``T_base_cam`` by PnP (SQPnP start, Levenberg–Marquardt refinement)."""
    points3d, points2d = _stack(observations)
    ok, rvec, tvec = cv2.solvePnP(points3d, points2d, K, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError(f"extrinsics: solvePnP failed on {len(points3d)} corners")
    rvec, tvec = cv2.solvePnPRefineLM(points3d, points2d, K, dist, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    T_base_cam = invert_transform(make_transform(R, tvec))
    return Extrinsics(
        T_base_cam=T_base_cam,
        reprojection_rms_px=reprojection_rms(T_base_cam, K, dist, observations),
        num_points=len(points3d),
    )


def colmap_camera_to_base(
    observations: Sequence[BoardObservation],
    K: np.ndarray,
    dist: np.ndarray,
    image_size: tuple[int, int],
    max_error_px: float = 2.0,
    seed: int = 0,
) -> tuple[np.ndarray, int]:
    """``T_base_cam`` by pycolmap's ``estimate_and_refine_absolute_pose``; also the inlier count.

    Pixels are undistorted with OpenCV first (a PINHOLE camera holds no
    distortion), then shifted to COLMAP's pixel-centre convention.
    """
    import pycolmap

    points3d, points2d = _stack(observations)
    undist = cv2.undistortPoints(points2d.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)
    camera = pycolmap.Camera(
        model="PINHOLE",
        width=int(image_size[0]),
        height=int(image_size[1]),
        params=[
            K[0, 0],
            K[1, 1],
            K[0, 2] + COLMAP_PIXEL_OFFSET,
            K[1, 2] + COLMAP_PIXEL_OFFSET,
        ],
    )
    options = pycolmap.AbsolutePoseEstimationOptions()
    options.ransac.max_error = max_error_px
    options.ransac.random_seed = seed
    result = pycolmap.estimate_and_refine_absolute_pose(
        undist + COLMAP_PIXEL_OFFSET, points3d, camera, options
    )
    if result is None:
        raise CalibrationError(
            f"extrinsics: pycolmap found no camera pose from {len(points3d)} corners"
        )
    cam_from_world = result["cam_from_world"]
    T_cam_base = make_transform(cam_from_world.rotation.matrix(), cam_from_world.translation)
    return invert_transform(T_cam_base), int(result["num_inliers"])
