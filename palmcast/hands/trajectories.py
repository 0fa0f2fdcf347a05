"""From per-frame palm poses to a clean T-step trajectory, or a counted rejection.

Missing detections inside a clip are filled when the gap is short (≤ ``max_gap``
frames): positions and translations linearly, the scale log-linearly
(s = s_a^{1-λ} s_b^{λ}) and rotations by slerp. Gaps at either end (at most
``max_end_gap`` frames) hold the nearest detection. A clip is rejected when the
hand is never visible, more than ``max_missing`` frames are missing, a gap is
too long, or one step jumps more than the plausibility bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from palmcast.errors import PalmcastError
from palmcast.geometry import delta

REASONS = ("hand_never_visible", "too_many_missing", "gap_too_long", "implausible_jump")


class TrajectoryError(PalmcastError, ValueError):
    """Bad trajectory parameters or poses of the wrong shape."""


@dataclass(frozen=True)
class TrajectoryConfig:
    """Gap filling and plausibility bounds (per step between sampled frames)."""

    max_gap: int = 2
    max_missing: int = 3
    max_end_gap: int = 1
    max_step_xy: float = 0.35  # normalised image units
    max_step_log_scale: float = 1.0  # |log s_t - log s_{t-1}|
    max_step_deg: float = 120.0  # rotation between consecutive frames

    def __post_init__(self) -> None:
        for name in ("max_gap", "max_missing", "max_end_gap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise TrajectoryError(f"labels param {name}={v!r} must be an integer >= 0")
        for name in ("max_step_xy", "max_step_log_scale", "max_step_deg"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise TrajectoryError(f"labels param {name}={v!r} must be a positive number")


@dataclass(frozen=True)
class Track:
    """A filled trajectory (T, 8) and which frames were detected, or a rejection reason."""

    poses: np.ndarray | None
    detected: np.ndarray  # (T,) bool
    reason: str | None = None
    detail: str = ""


def _runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True."""
    runs, t = [], 0
    while t < len(missing):
        if missing[t]:
            s = t
            while t < len(missing) and missing[t]:
                t += 1
            runs.append((s, t))
        else:
            t += 1
    return runs


def interpolate_poses(a: np.ndarray, b: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Poses between a and b (8,) at fractions lam (K,) -> (K, 8)."""
    out = np.empty((len(lam), 8))
    for d in (0, 1, 3, 4):
        out[:, d] = (1 - lam) * a[d] + lam * b[d]
    out[:, 2] = np.exp((1 - lam) * np.log(a[2]) + lam * np.log(b[2]))
    slerp = Slerp([0.0, 1.0], Rotation.from_rotvec(np.stack([a[5:], b[5:]])))
    out[:, 5:] = slerp(lam).as_rotvec()
    return out


def build_track(poses: np.ndarray, detected: np.ndarray, cfg: TrajectoryConfig) -> Track:
    """Fill short gaps of ``poses`` (T, 8; rows where ``detected`` is False are ignored) and check it."""
    poses = np.asarray(poses, dtype=np.float64)
    det = np.asarray(detected, dtype=bool)
    if poses.ndim != 2 or poses.shape[1] != 8 or det.shape != poses.shape[:1]:
        raise TrajectoryError(f"poses must be (T, 8) with a (T,) mask, got {poses.shape} and {det.shape}")
    n = len(det)
    if not det.any():
        return Track(None, det, "hand_never_visible", f"no detection in {n} frames")
    missing = int((~det).sum())
    if missing > cfg.max_missing:
        return Track(None, det, "too_many_missing", f"{missing} of {n} frames missing (max_missing={cfg.max_missing})")
    out = poses.copy()
    for s, e in _runs(~det):
        if e - s > cfg.max_gap:
            return Track(None, det, "gap_too_long", f"frames {s + 1}..{e} missing (max_gap={cfg.max_gap})")
        if (s == 0 or e == n) and e - s > cfg.max_end_gap:
            return Track(None, det, "gap_too_long",
                         f"frames {s + 1}..{e} missing at an end (max_end_gap={cfg.max_end_gap})")
        if s == 0:
            out[s:e] = out[e]
        elif e == n:
            out[s:e] = out[s - 1]
        else:
            lam = (np.arange(s, e) - (s - 1)) / (e - (s - 1))
            out[s:e] = interpolate_poses(out[s - 1], out[e], lam)
    steps = delta(out[:-1], out[1:])  # (T-1, 8)
    xy = np.linalg.norm(steps[:, :2], axis=1)
    ls = np.abs(steps[:, 2])
    deg = np.degrees(np.linalg.norm(steps[:, 5:], axis=1))
    for name, values, bound in (("palm step", xy, cfg.max_step_xy), ("log-scale step", ls, cfg.max_step_log_scale),
                                ("rotation step (deg)", deg, cfg.max_step_deg)):
        if values.max() > bound:
            t = int(values.argmax())
            return Track(None, det, "implausible_jump",
                         f"{name} {values[t]:.3g} between frames {t + 1} and {t + 2} exceeds {bound:g}")
    return Track(out, det)
