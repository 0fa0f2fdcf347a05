"""Predicted palm trajectory rows ``h`` → 3D palm poses in the camera and robot-base frames.

A row is ``h_t = (x, y, s, tx, ty, α, β, γ)`` (docs/formats.md): ``(x, y)`` the palm
centre in image coordinates normalised by ``(W, H)``, ``s`` the hand's image
scale, ``(α, β, γ)`` the hand rotation (axis-angle) in the OpenCV camera frame.

**First point.** The pixel ``u_1 = (x_1 W, y_1 H)`` is back-projected along its
ray ``r = K⁻¹ [u, v, 1]ᵀ`` (a point ``Z r`` has camera depth ``Z``). Its depth
``Z_1`` comes from the *depth rule*:

- ``"table"`` (the paper): the ray meets the known table plane
  ``n·X = d`` (robot-base frame, ``n = e_z``, ``d`` = table height). With the
  camera-to-base transform ``(R, c)``: ``Z_1 = (d − n·c) / (n·R r)``.
- ``"depth"``: the depth image at the pixel — for handles well above the
  table. Handles are thin (a few pixels), so the *nearest* valid depth within
  ``depth_window`` pixels is taken: the surface the hand would touch first.
- ``"surface"``: for a trajectory that starts in the air (a human reaches for
  the handle; h_1 is a ready pose, not the contact). With ``Z_t = λ / s_t``,
  ``λ = min_t D(u_t) s_t`` over the first ``surface_rows`` rows (D the depth
  image as above): the palm touches the visible surface at one of those rows
  and is in front of it at the others. Later rows are left out because pushing
  moves a surface: a drawer pushed shut passes behind its own initial front.

**Later points.** Depth is inversely proportional to the hand's image scale:
``Z_t = Z_1 s_1 / s_t`` (``"surface"`` fixes ``Z_1 s_1 = λ``), and ``P_t = Z_t K⁻¹ [x_t W, y_t H, 1]ᵀ``.

**Orientation.** ``R_cam_hand,t = exp([α, β, γ]_×)``; in the base frame
``R_base_hand,t = R · R_cam_hand,t``.

:func:`project_palm` is the exact inverse used by the oracle and the tests
(round trip below 1 mm).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from palmcast.config import one_of
from palmcast.deploy.errors import DeployInputError

__all__ = [
    "DEPTH_RULES",
    "CameraCalibration",
    "PalmPath",
    "depth_at",
    "image_scale",
    "inverse_project",
    "project_palm",
    "rays_on_plane",
]

DEPTH_RULES: tuple[str, ...] = ("surface", "table", "depth")  # ExecuteParams.depth_rule; the study uses "surface"


@dataclass(frozen=True)
class CameraCalibration:
    """A pinhole camera: intrinsics ``K`` (3, 3), ``image_size`` (W, H), camera-to-base ``T`` (4, 4).

    The camera frame is OpenCV's (x right, y down, z forward). ``table_height``
    is the table top's z in the base frame (0 in our world: base on the table).
    """

    K: np.ndarray
    image_size: tuple[int, int]
    camera_to_base: np.ndarray
    table_height: float = 0.0

    def __post_init__(self) -> None:
        K = np.asarray(self.K, float)
        T = np.asarray(self.camera_to_base, float)
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise DeployInputError(
                f"inverse_projection.py: K must be 3x3 and camera_to_base 4x4, got {K.shape} and {T.shape}"
            )
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise DeployInputError(
                "inverse_projection.py: camera_to_base's rotation is not a rotation"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "camera_to_base", T)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-base rotation (3, 3)."""
        return self.camera_to_base[:3, :3]

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in the base frame (3,)."""
        return self.camera_to_base[:3, 3]

    @classmethod
    def from_mapping(cls, data: dict[str, Any]) -> CameraCalibration:
        """From ``calibration.json``'s content: keys ``K``, ``image_size``, ``camera_to_base`` (+ ``table_height``)."""
        missing = [k for k in ("K", "image_size", "camera_to_base") if k not in data]
        if missing:
            raise DeployInputError(
                f"inverse_projection.py: calibration lacks {missing}; needs K, image_size, camera_to_base"
            )
        return cls(
            np.asarray(data["K"], float),
            tuple(data["image_size"]),
            np.asarray(data["camera_to_base"], float),
            float(data.get("table_height", 0.0)),
        )

    @classmethod
    def from_json(cls, path: Path) -> CameraCalibration:
        """Read ``calibration.json``."""
        return cls.from_mapping(json.loads(Path(path).read_text()))


@dataclass(frozen=True)
class PalmPath:
    """Palm poses of one trajectory: camera-frame points ``(T, 3)``, base-frame points and rotations."""

    points_camera: np.ndarray  # (T, 3)
    points_base: np.ndarray  # (T, 3)
    rotations_base: np.ndarray  # (T, 3, 3) hand-to-base


def image_scale(depth: np.ndarray, fx: float, width: int) -> np.ndarray:
    """The label-space hand scale at camera depth ``Z``: ``s = 2 f_x / (Z W)`` (docs/formats.md's ``s·crop/W``)."""
    return 2.0 * fx / (np.asarray(depth, float) * width)


def depth_at(depth_image: np.ndarray, u: float, v: float, window: int = 2) -> float:
    """The nearest valid (finite, > 0) depth in a ``(2·window+1)²`` patch around pixel ``(u, v)``."""
    h, w = depth_image.shape[:2]
    iu, iv = int(round(u)), int(round(v))
    if not (0 <= iu < w and 0 <= iv < h):
        raise DeployInputError(
            f"inverse_projection.py: pixel ({u:.1f}, {v:.1f}) is outside the {w}x{h} depth image"
        )
    patch = depth_image[
        max(0, iv - window) : iv + window + 1, max(0, iu - window) : iu + window + 1
    ]
    vals = patch[np.isfinite(patch) & (patch > 0)]
    if vals.size == 0:
        raise DeployInputError(f"inverse_projection.py: no valid depth near pixel ({iu}, {iv})")
    return float(np.min(vals))


def surface_scale(
    h: np.ndarray, uv1: np.ndarray, depth_image: np.ndarray, window: int = 2, rows: int = 0
) -> float:
    """``λ = min_t D(u_t)·s_t`` over the first ``rows`` rows (0: all), so that ``Z_t = λ / s_t``.

    ``uv1`` (T, 3): the rows' homogeneous pixels. The palm never passes behind the
    surface the depth image shows and touches it at one of those rows: for a human
    clip that starts before contact, the contact row, not the first.
    """
    n = len(h) if rows <= 0 else min(rows, len(h))
    scales = []
    for (u, v, _), s in zip(uv1[:n], h[:n, 2], strict=True):
        try:
            scales.append(depth_at(depth_image, u, v, window) * float(s))
        except DeployInputError:  # off the image, or no valid depth there: no constraint from this row
            continue
    if not scales:
        raise DeployInputError(
            f"inverse_projection.py: none of the first {n} rows has a pixel with valid depth; "
            "depth_rule='surface' needs one"
        )
    return min(scales)


def _check_h(h: np.ndarray) -> np.ndarray:
    h = np.asarray(h, float)
    if h.ndim != 2 or h.shape[1] != 8 or h.shape[0] < 1:
        raise DeployInputError(f"inverse_projection.py: trajectory must be (T, 8), got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise DeployInputError("inverse_projection.py: trajectory holds NaN or inf")
    if np.any(h[:, 2] <= 0):
        raise DeployInputError("inverse_projection.py: hand scale s must be > 0 in every row")
    return h


def inverse_project(
    h: np.ndarray,
    calib: CameraCalibration,
    depth_rule: str,
    depth_image: np.ndarray | None = None,
    depth_window: int = 2,
    surface_rows: int = 0,
) -> PalmPath:
    """Trajectory rows ``h`` (T, 8) → palm poses (see the module docstring for the math).

    ``depth_rule`` has no default here: the one default is ``ExecuteParams.depth_rule``.
    """
    h = _check_h(h)
    problem = one_of("depth_rule", depth_rule, DEPTH_RULES)
    if problem:
        raise DeployInputError(problem)
    W, H = calib.image_size
    uv1 = np.stack([h[:, 0] * W, h[:, 1] * H, np.ones(len(h))], axis=1)  # (T, 3)
    rays = uv1 @ np.linalg.inv(calib.K).T  # (T, 3), z = 1
    R, c = calib.rotation, calib.centre
    if depth_rule == "table":
        denom = float(R[2] @ rays[0])  # n·R r with n = e_z
        z1 = (calib.table_height - c[2]) / denom if abs(denom) > 1e-9 else -1.0
        if z1 <= 0:
            raise DeployInputError(
                f"inverse_projection.py: the first pixel's ray ({uv1[0, 0]:.1f}, {uv1[0, 1]:.1f}) "
                "does not meet the table in front of the camera; use depth_rule='depth'"
            )
    else:
        if depth_image is None:
            raise DeployInputError(f"inverse_projection.py: depth_rule={depth_rule!r} needs a depth image")
        if depth_rule == "depth":
            z1 = depth_at(depth_image, uv1[0, 0], uv1[0, 1], depth_window)
        else:
            z1 = surface_scale(h, uv1, depth_image, depth_window, surface_rows) / h[0, 2]
    z = z1 * h[0, 2] / h[:, 2]  # (T,)
    p_cam = rays * z[:, None]  # (T, 3)
    p_base = p_cam @ R.T + c  # (T, 3)
    r_cam = Rotation.from_rotvec(h[:, 5:8]).as_matrix()  # (T, 3, 3)
    r_base = np.einsum("ij,tjk->tik", R, r_cam)  # (T, 3, 3)
    return PalmPath(p_cam, p_base, r_base)


def rays_on_plane(h: np.ndarray, calib: CameraCalibration, height: float) -> np.ndarray:
    """Where each row's pixel ray meets the horizontal plane ``z = height`` (base frame): (T, 3).

    ``X = c + λ R r`` with ``λ = (height − c_z) / (R r)_z`` (motion kept in a known plane).
    """
    h = _check_h(h)
    W, H = calib.image_size
    uv1 = np.stack([h[:, 0] * W, h[:, 1] * H, np.ones(len(h))], axis=1)  # (T, 3)
    d = uv1 @ np.linalg.inv(calib.K).T @ calib.rotation.T  # (T, 3) ray directions, base frame
    lam = (height - calib.centre[2]) / np.where(np.abs(d[:, 2]) > 1e-9, d[:, 2], np.nan)
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise DeployInputError(
            f"inverse_projection.py: a pixel ray does not meet the plane z = {height:.3f} in front of the camera"
        )
    return calib.centre[None] + lam[:, None] * d


def project_palm(
    points_base: np.ndarray,
    rotations_base: np.ndarray,
    calib: CameraCalibration,
) -> np.ndarray:
    """Base-frame palm poses (T, 3), (T, 3, 3) → trajectory rows ``h`` (T, 8), ``tx = ty = 0``.

    ``x = (f_x X/Z + c_x)/W``, ``y = (f_y Y/Z + c_y)/H``, ``s`` from :func:`image_scale`,
    rotation ``log(Rᵀ R_base_hand)``.
    """
    pts = np.asarray(points_base, float).reshape(-1, 3)
    R, c = calib.rotation, calib.centre
    p_cam = (pts - c) @ R  # (T, 3): Rᵀ (p − c) row-wise
    if np.any(p_cam[:, 2] <= 1e-6):
        raise DeployInputError("inverse_projection.py: a palm point lies behind the camera")
    W, H = calib.image_size
    uvw = p_cam @ calib.K.T  # (T, 3)
    x = uvw[:, 0] / uvw[:, 2] / W
    y = uvw[:, 1] / uvw[:, 2] / H
    s = image_scale(p_cam[:, 2], calib.K[0, 0], W)
    r_cam = np.einsum("ji,tjk->tik", R, np.asarray(rotations_base, float).reshape(-1, 3, 3))
    rv = Rotation.from_matrix(r_cam).as_rotvec()  # (T, 3)
    zeros = np.zeros(len(pts))
    return np.stack([x, y, s, zeros, zeros, rv[:, 0], rv[:, 1], rv[:, 2]], axis=1)
