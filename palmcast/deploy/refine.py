"""Grasp refinement from the RGB-D image alone: put the forecast's contact on something graspable.

A forecast trained on human videos says roughly where the hand goes; a handle
needs the gripper within about 2 % of the image (the deploy probe). A real
robot would look at its depth image before closing the gripper, and so may
this deployment (a deviation from literal execution, named in the report).

Rule: back-project the depth image (camera frame); fit a plane to the points
around the forecast's contact pixel (row ``row`` of ``h``) — the surface a handle
is mounted on — robustly (least squares, refitted on the points within
``plane_tolerance`` of it); take the pixels within ``radius`` of the contact
(x/W, y/H) whose point stands ``min_height``–``max_height`` proud of that plane
towards the camera; move the whole trajectory in the image by the offset to the
nearest one, so its shape is kept. No candidate: the forecast is executed as it is.
Nothing here reads the simulator: only the depth image and the calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.inverse_projection import CameraCalibration


@dataclass(frozen=True)
class RefineParams:
    """``trials.execute.refine``: off by default (literal execution)."""

    enabled: bool = False
    row: int = 3  # 1-based row of h that reaches contact (smoke clips: two rows of approach first)
    radius: float = 0.07  # search radius around the contact, x/W, y/H
    min_height: float = 0.012  # m proud of the local plane
    max_height: float = 0.06
    plane_radius: float = 0.14  # the plane is fitted to the points within this radius (x/W, y/H)
    plane_tolerance: float = 0.01  # m: inliers of the refit

    def __post_init__(self) -> None:
        if self.row < 1:
            raise DeployInputError(f"row: {self.row} must be >= 1 (1-based row of h)")
        if not 0 < self.radius <= self.plane_radius:
            raise DeployInputError(f"radius: {self.radius} must be in (0, plane_radius={self.plane_radius}]")
        if not 0 <= self.min_height < self.max_height:
            raise DeployInputError(f"min_height: {self.min_height} must be >= 0 and < max_height={self.max_height}")
        if self.plane_tolerance <= 0:
            raise DeployInputError(f"plane_tolerance: {self.plane_tolerance} must be > 0")


def _plane(points: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(centroid, unit normal) of a plane through ``points`` (N, 3), refitted twice on its inliers."""
    sel = points
    for _ in range(3):
        if len(sel) < 3:
            return None
        c = sel.mean(0)
        _, _, vt = np.linalg.svd(sel - c, full_matrices=False)
        n = vt[-1]
        resid = np.abs((points - c) @ n)
        sel = points[resid < max(tolerance, np.median(resid))]
    return c, n


def refine_contact(h: np.ndarray, depth: np.ndarray, calib: CameraCalibration,
                   params: RefineParams) -> tuple[np.ndarray, tuple[float, float] | None]:
    """Rows ``h`` moved in the image so that row ``params.row`` lands on the nearest proud pixel.

    Returns the moved rows and the shift (dx, dy) in x/W, y/H, or ``h`` unchanged and None.
    """
    h = np.asarray(h, float)
    if not params.enabled:
        return h, None
    row = params.row - 1
    if row >= len(h):
        raise DeployInputError(f"trials.execute.refine.row: {params.row} is beyond the forecast's {len(h)} rows")
    W, H = calib.image_size
    if depth.shape != (H, W):
        raise DeployInputError(f"refine: depth image {depth.shape} does not match the calibration's {(H, W)}")
    cx, cy = float(h[row, 0]), float(h[row, 1])
    if not (np.isfinite(cx) and np.isfinite(cy)):
        return h, None
    vv, uu = np.mgrid[0:H, 0:W]
    dist = np.hypot((uu + 0.5) / W - cx, (vv + 0.5) / H - cy)  # (H, W) in x/W, y/H
    near = (dist <= params.plane_radius) & np.isfinite(depth) & (depth > 0)
    if near.sum() < 3:
        return h, None
    z = depth[near]
    rays = np.linalg.inv(calib.K) @ np.stack([uu[near] + 0.5, vv[near] + 0.5, np.ones_like(z)])
    pts = (rays * z).T  # (N, 3) camera frame
    fit = _plane(pts, params.plane_tolerance)
    if fit is None:
        return h, None
    c, n = fit
    if n @ c > 0:  # the normal towards the camera (at the origin)
        n = -n
    height = (pts - c) @ n
    d = dist[near]
    ok = (height >= params.min_height) & (height <= params.max_height) & (d <= params.radius)
    if not ok.any():
        return h, None
    i = np.flatnonzero(ok)[np.argmin(d[ok])]
    dx = (uu[near][i] + 0.5) / W - cx
    dy = (vv[near][i] + 0.5) / H - cy
    out = h.copy()
    out[:, 0] += dx
    out[:, 1] += dy
    return out, (float(dx), float(dy))
