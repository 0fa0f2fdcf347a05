"""The 3D scene-flow baseline: dominant 3D motion between the initial and goal RGB-D images.

The paper's baseline runs RAFT-3D (CUDA, downloaded weights); we substitute it
with classical dense optical flow (OpenCV DIS) lifted to 3D with both depth
images and the calibrated intrinsics:

1. Flow ``f`` from the initial to the goal grey image, and back (``f'``);
   pixels that fail the forward–backward check ``‖f(p) + f'(p + f(p))‖ < τ_fb + ρ‖f(p)‖``
   (occlusions, disocclusions) are dropped, and so are depths beyond ``max_depth``.
2. Lift: ``P_0 = D_0(p) K⁻¹ [p, 1]``, ``P_1 = D_1(p + f) K⁻¹ [p + f, 1]`` (camera
   frame, OpenCV axes), so each kept pixel has a 3D displacement ``ΔP = P_1 − P_0``.
3. Moving region: pixels with ``min_motion < ‖ΔP‖ < max_motion``; the largest
   connected component (after a morphological opening) is the object that moved.
4. Dominant motion: the coordinate-wise median ``m`` of ``ΔP`` over the region,
   refined on the inliers ``‖ΔP − m‖ < max(inlier_frac·‖m‖, inlier_abs)``;
   the region's start point is the median of its ``P_0`` over the inliers.

`scene_flow_trajectory` then drives the tool centre point from that start point
along the motion in ``T`` evenly spaced waypoints, with a fixed horizontal grasp,
and writes it as trajectory rows ``h`` (T, 8) through the same camera model as
the learned policies (`palmcast.deploy.inverse_projection.project_palm`), so it
goes through the same deploy and IK path.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from palmcast.deploy.gripper import palm_from_tcp
from palmcast.deploy.inverse_projection import CameraCalibration, project_palm
from palmcast.trials.errors import TrialsError

__all__ = ["FlowParams", "SceneFlow", "SceneFlowError", "estimate", "horizontal_grasp", "scene_flow_trajectory"]


class SceneFlowError(TrialsError):
    """The images given to the scene-flow baseline are malformed."""


@dataclass(frozen=True)
class FlowParams:
    """The scene-flow baseline's parameters (``trials.scene_flow``): thresholds of
    :func:`estimate` (metres and pixels), and the trajectory's ``horizon`` (rows) and
    ``gain`` (the fraction of the found motion the TCP follows) of :func:`scene_flow_trajectory`."""

    min_motion: float = 0.01  # m: smaller 3D displacements are background / noise
    max_motion: float = 0.6  # m: larger ones are mismatches
    fb_tolerance: float = 1.0  # px: forward–backward consistency, absolute part ...
    fb_relative: float = 0.5  # ... plus this fraction of the flow's length
    max_depth: float = 10.0  # m: farther depths are background beyond the scene (sky, far plane)
    min_region: int = 30  # px: smaller moving regions are noise
    inlier_frac: float = 0.5
    inlier_abs: float = 0.01  # m
    open_kernel: int = 3  # px: morphological opening of the moving mask
    horizon: int = 7  # trajectory rows, as the learned policies' T
    gain: float = 1.0

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (trials.scene_flow.)
        if not 0 < self.min_motion < self.max_motion:
            raise SceneFlowError(f"min_motion: need 0 < min_motion < max_motion, got {self.min_motion}, {self.max_motion}")
        for name, low in (("fb_tolerance", 0.0), ("gain", 0.0)):
            if not getattr(self, name) > low:
                raise SceneFlowError(f"{name}: {getattr(self, name)} must be > {low:g}")
        for name, low in (("min_region", 1), ("open_kernel", 1), ("horizon", 2)):
            if getattr(self, name) < low:
                raise SceneFlowError(f"{name}: {getattr(self, name)} must be >= {low}")


@dataclass(frozen=True)
class SceneFlow:
    """The dominant rigid motion found between two RGB-D frames (camera frame, OpenCV axes).

    ``start``: (3,) median initial 3D point of the moving region; ``motion``: (3,)
    its median displacement; ``mask``: (H, W) bool, the region; ``inliers``:
    how many region pixels agree with ``motion``; ``found``: False when no
    region moved (then ``motion`` is zero).
    """

    start: np.ndarray
    motion: np.ndarray
    mask: np.ndarray
    inliers: int
    found: bool


def _grey(rgb: np.ndarray) -> np.ndarray:
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise SceneFlowError(f"scene_flow.py: images must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def dense_flow(grey0: np.ndarray, grey1: np.ndarray) -> np.ndarray:
    """DIS optical flow (H, W, 2) from ``grey0`` to ``grey1`` (medium preset, one thread: deterministic)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        return dis.calc(grey0, grey1, None)
    finally:
        cv2.setNumThreads(threads)


def _backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (N,), (N,) with depths (N,) → camera points (N, 3)."""
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def estimate(
    rgb0: np.ndarray,
    rgb1: np.ndarray,
    depth0: np.ndarray,
    depth1: np.ndarray,
    K: np.ndarray,
    params: FlowParams | None = None,
) -> SceneFlow:
    """The dominant 3D motion from frame 0 to frame 1 (see the module docstring)."""
    p = params or FlowParams()
    g0, g1 = _grey(rgb0), _grey(rgb1)
    h, w = g0.shape
    if g1.shape != (h, w) or depth0.shape[:2] != (h, w) or depth1.shape[:2] != (h, w):
        raise SceneFlowError(
            f"scene_flow.py: image and depth sizes differ: {rgb0.shape}, {rgb1.shape}, {depth0.shape}, {depth1.shape}"
        )
    K = np.asarray(K, float)
    fw = dense_flow(g0, g1)  # (H, W, 2)
    bw = dense_flow(g1, g0)  # (H, W, 2)
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)  # (H, W)
    u1, v1 = uu + fw[..., 0], vv + fw[..., 1]
    back = cv2.remap(bw, u1, v1, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(1e6, 1e6))
    fb_err = np.linalg.norm(fw + back, axis=2)  # (H, W)
    consistent = fb_err < p.fb_tolerance + p.fb_relative * np.linalg.norm(fw, axis=2)
    d1 = cv2.remap(depth1.astype(np.float32), u1, v1, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    d0 = depth0.astype(np.float32)
    valid = consistent & (d0 > 0) & (d0 < p.max_depth) & (d1 > 0) & (d1 < p.max_depth)
    valid &= (u1 >= 0) & (u1 <= w - 1) & (v1 >= 0) & (v1 <= h - 1)
    idx = np.flatnonzero(valid)
    P0 = _backproject(uu.ravel()[idx], vv.ravel()[idx], d0.ravel()[idx], K)  # (N, 3)
    P1 = _backproject(u1.ravel()[idx], v1.ravel()[idx], d1.ravel()[idx], K)  # (N, 3)
    disp = P1 - P0  # (N, 3)
    mag = np.linalg.norm(disp, axis=1)
    moving = np.zeros(h * w, np.uint8)
    moving[idx[(mag > p.min_motion) & (mag < p.max_motion)]] = 1
    moving = moving.reshape(h, w)
    if p.open_kernel > 1:
        moving = cv2.morphologyEx(moving, cv2.MORPH_OPEN, np.ones((p.open_kernel, p.open_kernel), np.uint8))
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(moving, connectivity=8)
    none = SceneFlow(np.zeros(3), np.zeros(3), np.zeros((h, w), bool), 0, False)
    if n_lab <= 1:
        return none
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < p.min_region:
        return none
    region = labels == best  # (H, W)
    pos = np.full(h * w, -1, np.int64)
    pos[idx] = np.arange(idx.size)
    sel = pos[np.flatnonzero(region)]
    sel = sel[sel >= 0]
    d_reg, p_reg = disp[sel], P0[sel]  # (M, 3)
    m = np.median(d_reg, axis=0)
    tol = max(p.inlier_frac * float(np.linalg.norm(m)), p.inlier_abs)
    inl = np.linalg.norm(d_reg - m, axis=1) < tol
    if inl.sum() >= 3:
        m = np.median(d_reg[inl], axis=0)
        start = np.median(p_reg[inl], axis=0)
    else:
        start = np.median(p_reg, axis=0)
    return SceneFlow(start, m, region, int(inl.sum()), bool(np.linalg.norm(m) > 0))


def horizontal_grasp(approach_base: np.ndarray) -> np.ndarray:
    """A TCP rotation (3, 3) in the base frame approaching horizontally along ``approach_base``.

    TCP ``z`` = the horizontal part of the approach, ``y`` = world up (fingers close
    vertically, across a horizontal bar), ``x = y × z``.
    """
    a = np.asarray(approach_base, float).copy()
    a[2] = 0.0
    n = np.linalg.norm(a)
    z = a / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 0.0, 1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


def scene_flow_trajectory(
    flow: SceneFlow,
    calib: CameraCalibration,
    horizon: int = 7,
    gain: float = 1.0,
) -> np.ndarray:
    """Trajectory rows ``h`` (T, 8): TCP from the region's start point along ``gain · motion``.

    Waypoint ``t`` (0-based) of the TCP: ``p_t = start + t/(T−1) · gain · m`` in the
    base frame; the grasp approaches horizontally from the robot base (the base
    frame's origin) towards the start point. TCP poses become palm poses through
    the gripper convention and then rows ``h`` through the calibrated camera.
    """
    if horizon < 2:
        raise SceneFlowError(f"scene_flow.py: horizon must be >= 2, got {horizon}")
    R, c = calib.rotation, calib.centre
    start = R @ flow.start + c  # (3,) base frame
    motion = R @ flow.motion  # (3,)
    r_tcp = horizontal_grasp(start)
    frac = np.linspace(0.0, 1.0, horizon)[:, None]  # (T, 1)
    tcp = start[None, :] + frac * gain * motion[None, :]  # (T, 3)
    palms, rots = zip(*(palm_from_tcp(p, r_tcp) for p in tcp), strict=True)
    return project_palm(np.stack(palms), np.stack(rots), calib)  # (T, 8)
