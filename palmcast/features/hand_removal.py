"""Remove the hands from a frame before it is encoded, so the model learns where the
interaction starts from the scene and not from where the hand already is.

A clip's first frame shows the hand at h_1: a model can lower its training loss by
finding the hand, and then fails on the robot's images, which have no hand in them
(evaluate measures this on synthesize's hand-free renders). As in
affordance-from-video work that removes the human before learning from the scene,
each detected hand's FrankMocap crop box, padded, and its forearm (a strip from the
wrist away from the middle knuckle to the image border, as wide as half the box:
the arm points at the hand as plainly as the hand does) are filled in from their
surroundings with OpenCV's Telea inpainting; no learned model, nothing to download.
Input per hand (labels' ``hand_boxes.npy``): [x, y, w, h, wrist x, y, knuckle x, y],
normalised by the image size.
"""

from __future__ import annotations

import cv2
import numpy as np

from palmcast.features.errors import FeaturesError


def removal_mask(shape: tuple[int, int], hands: np.ndarray, pad: float) -> np.ndarray:
    """uint8 mask (H, W), 255 on each hand's padded box and forearm strip; NaN hands are skipped."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    for x, y, bw, bh, wx, wy, kx, ky in np.asarray(hands, np.float64).reshape(-1, 8):
        if not np.all(np.isfinite([x, y, bw, bh])) or bw <= 0 or bh <= 0:
            continue
        x0, y0 = int(np.floor((x - pad * bw) * w)), int(np.floor((y - pad * bh) * h))
        x1, y1 = int(np.ceil((x + (1 + pad) * bw) * w)), int(np.ceil((y + (1 + pad) * bh) * h))
        mask[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = 255
        wrist, knuckle = np.array([wx * w, wy * h]), np.array([kx * w, ky * h])
        d = wrist - knuckle
        if np.all(np.isfinite(d)) and np.linalg.norm(d) > 1e-6:
            far = wrist + d / np.linalg.norm(d) * 2 * (w + h)  # past the border
            width = max(1, int(round(0.5 * max(bw * w, bh * h))))
            p0, p1 = (tuple(int(round(float(v))) for v in q) for q in (wrist, far))
            cv2.line(mask, p0, p1, 255, width)
    return mask


def remove_hands(image: np.ndarray, hands: np.ndarray, pad: float = 0.25, radius: int = 5) -> np.ndarray:
    """(H, W, 3) uint8 RGB with ``hands`` (K, 8) inpainted; the input is not changed."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise FeaturesError(f"remove_hands: expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    if pad < 0:
        raise FeaturesError(f"remove_hands: pad={pad} must be >= 0")
    mask = removal_mask(image.shape[:2], hands, pad)
    if not mask.any():
        return image.copy()
    return cv2.inpaint(np.ascontiguousarray(image), mask, radius, cv2.INPAINT_TELEA)
