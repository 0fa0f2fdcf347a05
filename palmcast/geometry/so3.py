"""Rotations: axis-angle vectors <-> rotation matrices, vectorised over leading axes.

The exponential map sends an axis-angle vector ``w = θ·n`` (|n| = 1) to

.. math:: R = \\exp([w]_\\times) = I + \\sin θ [n]_\\times + (1 - \\cos θ) [n]_\\times^2

and the logarithm returns the vector with θ in [0, π]. Both use scipy's
``Rotation`` (robust near θ = 0 and θ = π).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from palmcast.errors import PalmcastError


class GeometryError(PalmcastError, ValueError):
    """A geometric input that has the wrong shape or is not finite."""


def _check(x: np.ndarray, tail: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape[arr.ndim - len(tail) :] != tail:
        raise GeometryError(f"{what} must have trailing shape {tail}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what} contains NaN or infinite values")
    return arr


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3) -> rotation matrices (..., 3, 3)."""
    w = _check(rotvec, (3,), "rotvec")
    lead = w.shape[:-1]
    mats = Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix()  # (M, 3, 3)
    return mats.reshape(*lead, 3, 3)


def log_so3(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle (..., 3) with angle in [0, π]."""
    r = _check(matrix, (3, 3), "rotation matrix")
    lead = r.shape[:-2]
    vecs = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec()  # (M, 3)
    return vecs.reshape(*lead, 3)


def project_to_so3(matrix: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to each (..., 3, 3) matrix, via SVD: U·diag(1,1,det)·Vᵀ."""
    m = _check(matrix, (3, 3), "matrix")
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))  # (...)
    fix = np.ones(m.shape[:-2] + (3,))
    fix[..., 2] = d
    return (u * fix[..., None, :]) @ vt


def angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees between rotation matrices: |log(R_aᵀ R_b)|."""
    a = _check(r_a, (3, 3), "rotation matrix")
    b = _check(r_b, (3, 3), "rotation matrix")
    rel = np.swapaxes(a, -1, -2) @ b  # (..., 3, 3)
    return np.degrees(np.linalg.norm(log_so3(rel), axis=-1))  # exact near 0, unlike arccos
