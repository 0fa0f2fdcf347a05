"""The palm-pose delta operators ⊖ and ⊕ (docs/formats.md, "Hand-trajectory conventions").

A pose is h = (x, y, s, tx, ty, α, β, γ): palm centre, image scale, weak-perspective
translation, axis-angle rotation w = (α, β, γ) with R = exp(w). The delta
a = h_t ⊖ h_{t-1} is

.. math::
    a_{xy} = xy_t - xy_{t-1},\\quad a_s = \\log s_t - \\log s_{t-1},\\quad
    a_{t} = t_t - t_{t-1},\\quad a_w = \\log(R_{t-1}^\\top R_t)

and ⊕ inverts it: h_t = h_{t-1} ⊕ a with s_t = s_{t-1} e^{a_s} and
R_t = R_{t-1} exp(a_w). Rotations compose; they are never subtracted as vectors.
"""

from __future__ import annotations

import numpy as np

from palmcast.geometry.so3 import GeometryError, exp_so3, log_so3

POSE_DIM = 8
ROT = slice(5, 8)


def _poses(h: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(h, dtype=np.float64)
    if arr.shape[-1:] != (POSE_DIM,):
        raise GeometryError(f"{what} must have trailing dimension 8 (x, y, s, tx, ty, α, β, γ), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what} contains NaN or infinite values")
    return arr


def delta(h_prev: np.ndarray, h_next: np.ndarray) -> np.ndarray:
    """a = h_next ⊖ h_prev for poses (..., 8); the scale s must be positive."""
    p = _poses(h_prev, "h_prev")
    n = _poses(h_next, "h_next")
    if np.any(p[..., 2] <= 0) or np.any(n[..., 2] <= 0):
        raise GeometryError("scale s (index 2) must be positive to take its logarithm")
    a = np.empty(np.broadcast_shapes(p.shape, n.shape))
    a[..., 0:2] = n[..., 0:2] - p[..., 0:2]
    a[..., 2] = np.log(n[..., 2]) - np.log(p[..., 2])
    a[..., 3:5] = n[..., 3:5] - p[..., 3:5]
    r_p = exp_so3(p[..., ROT])  # (..., 3, 3)
    r_n = exp_so3(n[..., ROT])
    a[..., ROT] = log_so3(np.swapaxes(r_p, -1, -2) @ r_n)
    return a


def compose(h_prev: np.ndarray, a: np.ndarray) -> np.ndarray:
    """h_next = h_prev ⊕ a, the inverse of :func:`delta`."""
    p = _poses(h_prev, "h_prev")
    d = _poses(a, "a")
    h = np.empty(np.broadcast_shapes(p.shape, d.shape))
    h[..., 0:2] = p[..., 0:2] + d[..., 0:2]
    h[..., 2] = p[..., 2] * np.exp(d[..., 2])
    h[..., 3:5] = p[..., 3:5] + d[..., 3:5]
    h[..., ROT] = log_so3(exp_so3(p[..., ROT]) @ exp_so3(d[..., ROT]))
    return h


def to_deltas(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory (..., T, 8) -> (h_1 (..., 8), a_2..a_T (..., T-1, 8))."""
    h = _poses(traj, "trajectory")
    if h.ndim < 2 or h.shape[-2] < 1:
        raise GeometryError(f"trajectory must have shape (..., T, 8) with T >= 1, got {h.shape}")
    return h[..., 0, :].copy(), delta(h[..., :-1, :], h[..., 1:, :])


def from_deltas(h1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(h_1 (..., 8), deltas (..., T-1, 8)) -> trajectory (..., T, 8) by repeated ⊕."""
    start = _poses(h1, "h1")
    steps = _poses(a, "a")
    out = [start]
    for t in range(steps.shape[-2]):
        out.append(compose(out[-1], steps[..., t, :]))
    return np.stack(out, axis=-2)
