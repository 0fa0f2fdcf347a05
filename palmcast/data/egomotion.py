"""Ego-motion compensation: homographies from each frame of a clip to its first frame.

Consecutive frames are matched — Shi-Tomasi corners tracked with pyramidal
Lucas-Kanade (forward-backward checked, sub-pixel), or ORB features
(brute-force Hamming, Lowe ratio test) where tracking fails — and a homography
H_{t-1←t} is fitted with RANSAC; the chain

.. math:: H_{1\\leftarrow t} = H_{1\\leftarrow 2} H_{2\\leftarrow 3} \\cdots H_{t-1\\leftarrow t}

maps frame-t pixels into frame 1, as forecasting work on EPIC-KITCHENS does. Hand
regions can be masked out so the fit follows the scene, not the hand. With
intrinsics K, a rotation-only camera gives R_{1←t} = polar(K⁻¹ H_{1←t} K).
OpenCV's RANSAC is seeded internally, so results are deterministic.

A pair that neither method fits says why (``causes``): features found, matches kept
and RANSAC inliers against ``min_inliers``. What a failed pair does is the caller's
choice: break the chain (``still=False``) or take the camera as still across it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from palmcast.geometry import project_to_so3


@dataclass(frozen=True)
class EgoMotionConfig:
    """Feature and RANSAC settings."""

    features: int = 1000
    ratio: float = 0.75
    ransac_px: float = 1.5
    min_inliers: int = 12


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def _fit(src: np.ndarray, dst: np.ndarray, cfg: EgoMotionConfig, why: list[str] | None = None,
         found: str = "") -> np.ndarray | None:
    """RANSAC homography of matched points; on failure appends the cause to ``why``."""
    if len(src) < cfg.min_inliers:
        if why is not None:
            why.append(f"{found}{len(src)} matched < min_inliers {cfg.min_inliers}")
        return None
    h, inliers = cv2.findHomography(src, dst, cv2.RANSAC, cfg.ransac_px, maxIters=2000, confidence=0.999)
    n_in = 0 if inliers is None else int(inliers.sum())
    if h is None or n_in < cfg.min_inliers:
        if why is not None:
            why.append(f"{found}{len(src)} matched, {n_in} RANSAC inliers < min_inliers {cfg.min_inliers}")
        return None
    return h / h[2, 2]


def tracked_homography(img_a: np.ndarray, img_b: np.ndarray, cfg: EgoMotionConfig = EgoMotionConfig(),
                       mask_a: np.ndarray | None = None, mask_b: np.ndarray | None = None,
                       why: list[str] | None = None) -> np.ndarray | None:
    """H (3, 3) with p_a ~ H p_b from Shi-Tomasi corners of b tracked into a (pyramidal LK, forward-backward checked)."""
    ga, gb = _gray(img_a), _gray(img_b)
    pts = cv2.goodFeaturesToTrack(gb, maxCorners=cfg.features, qualityLevel=0.01, minDistance=4, mask=mask_b)
    if pts is None or len(pts) < cfg.min_inliers:
        if why is not None:
            why.append(f"tracking: {0 if pts is None else len(pts)} corners < min_inliers {cfg.min_inliers}")
        return None
    lk = {"winSize": (15, 15), "maxLevel": 3, "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    fwd, st1, _ = cv2.calcOpticalFlowPyrLK(gb, ga, pts, None, **lk)  # (M, 1, 2) in a
    back, st2, _ = cv2.calcOpticalFlowPyrLK(ga, gb, fwd, None, **lk)
    good = (st1[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < 0.5)
    if mask_a is not None:
        xy = np.round(fwd[:, 0]).astype(int)
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < mask_a.shape[1]) & (xy[:, 1] >= 0) & (xy[:, 1] < mask_a.shape[0])
        good &= inside
        good[inside] &= mask_a[xy[inside, 1], xy[inside, 0]] > 0
    return _fit(pts[good, 0], fwd[good, 0], cfg, why, f"tracking: {len(pts)} corners, ")


def pair_homography(img_a: np.ndarray, img_b: np.ndarray, cfg: EgoMotionConfig = EgoMotionConfig(),
                    mask_a: np.ndarray | None = None, mask_b: np.ndarray | None = None,
                    why: list[str] | None = None) -> np.ndarray | None:
    """H (3, 3) with p_a ~ H p_b: tracked corners first (sub-pixel), ORB matches if tracking fails; None if
    neither fits (then ``why`` gets both methods' causes)."""
    h = tracked_homography(img_a, img_b, cfg, mask_a, mask_b, why)
    return h if h is not None else orb_homography(img_a, img_b, cfg, mask_a, mask_b, why)


def orb_homography(img_a: np.ndarray, img_b: np.ndarray, cfg: EgoMotionConfig = EgoMotionConfig(),
                   mask_a: np.ndarray | None = None, mask_b: np.ndarray | None = None,
                   why: list[str] | None = None) -> np.ndarray | None:
    """H (3, 3) with p_a ~ H p_b from ORB + RANSAC; None if too few inliers."""
    orb = cv2.ORB_create(nfeatures=cfg.features)
    ka, da = orb.detectAndCompute(_gray(img_a), mask_a)
    kb, db = orb.detectAndCompute(_gray(img_b), mask_b)
    if da is None or db is None or len(ka) < 4 or len(kb) < 4:
        if why is not None:
            why.append(f"ORB: {len(ka)} and {len(kb)} keypoints (need 4 each)")
        return None
    matches = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(db, da, k=2)
    good = [m[0] for m in matches if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
    src = np.float32([kb[m.queryIdx].pt for m in good]).reshape(-1, 2)  # (M, 2) in image b
    dst = np.float32([ka[m.trainIdx].pt for m in good]).reshape(-1, 2)  # (M, 2) in image a
    return _fit(src, dst, cfg, why, f"ORB: {len(ka)}/{len(kb)} keypoints, ")


def chain_to_first(images: Sequence[np.ndarray], cfg: EgoMotionConfig = EgoMotionConfig(),
                   masks: Sequence[np.ndarray | None] | None = None, still: bool = False,
                   causes: dict[int, str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Homographies (T, 3, 3) mapping frame t into frame 1, and a (T,) bool of which were found.

    A failed pair (t-1, t) is recorded in ``causes[t]``. With ``still=False`` it breaks
    the chain: that frame and every later one get the identity and ``False``. With
    ``still=True`` the camera is taken as still across it (H_{t-1←t} = I) and the
    chain goes on; ``ok[t]`` is still False for the frames it reached that way.
    """
    n = len(images)
    masks = list(masks) if masks is not None else [None] * n
    out = np.tile(np.eye(3), (n, 1, 1))  # (T, 3, 3)
    ok = np.zeros(n, dtype=bool)
    ok[0] = True
    for t in range(1, n):
        why: list[str] = []
        step = pair_homography(images[t - 1], images[t], cfg, masks[t - 1], masks[t], why)
        if step is None and causes is not None:
            causes[t] = "; ".join(why)
        if step is None and still:
            out[t] = out[t - 1]
            continue
        if step is None:
            break
        out[t] = out[t - 1] @ step
        out[t] /= out[t][2, 2]
        ok[t] = ok[t - 1]
    return out, ok


def scale_homography(h: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """A homography fitted on images resized by (sx, sy), expressed at full resolution: S⁻¹ H S."""
    s = np.diag([sx, sy, 1.0])
    return np.linalg.inv(s) @ h @ s


def rotation_from_homography(h: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Camera rotation R_{1←t} (3, 3) of a rotation-only homography: polar(K⁻¹ H K), det = +1."""
    m = np.linalg.inv(k) @ h @ k
    m = m / np.cbrt(np.linalg.det(m))
    return project_to_so3(m)


def hand_mask(shape: tuple[int, int], boxes: Sequence[np.ndarray], pad: float = 0.0) -> np.ndarray:
    """uint8 mask (H, W): 255 everywhere except the padded xywh boxes (hands)."""
    mask = np.full(shape, 255, np.uint8)
    for x, y, w, h in boxes:
        x0, y0 = int(max(0, x - pad * w)), int(max(0, y - pad * h))
        x1, y1 = int(min(shape[1], x + (1 + pad) * w)), int(min(shape[0], y + (1 + pad) * h))
        mask[y0:y1, x0:x1] = 0
    return mask
