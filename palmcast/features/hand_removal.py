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

The padded box hides what the hand is about to touch: at a clip's first frame the hand is
near the contact, and a box padded by a quarter of FrankMocap's crop (itself larger than the
hand) covers the handle too. With the hand's 21 joints (labels' ``hand_joints.npy``,
FrankMocap's ``pred_joints_img``; ``features.hand_mask: joints``) the mask is the joints'
convex hull and the bones between them, widened by a finger's thickness (a sixth of the hand's
span), and a forearm strip a third of the span wide: the hand goes, the scene beside it stays.
A hand without finite joints falls back to its box.
"""

from __future__ import annotations

import cv2
import numpy as np

from palmcast.features.errors import FeaturesError

# OpenPose hand skeleton: wrist 0, then four joints per finger (thumb 1-4 ... little 17-20)
BONES = tuple((0 if j % 4 == 1 else j - 1, j) for j in range(1, 21))


def joint_mask(mask: np.ndarray, joints: np.ndarray) -> bool:
    """Draw one hand's tight mask from its (21, 2) normalised joints into ``mask``; False if they are not finite."""
    h, w = mask.shape
    px = np.asarray(joints, np.float64).reshape(21, 2) * [w, h]
    if not np.all(np.isfinite(px)):
        return False
    span = float(np.max(np.linalg.norm(px - px[0], axis=1)))
    thick = max(2, int(round(span / 6)))
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(px).astype(np.int32)), 255)
    for a, b in BONES:
        cv2.line(mask, tuple(int(v) for v in np.round(px[a])), tuple(int(v) for v in np.round(px[b])), 255, thick)
    d = px[0] - px[9]  # knuckle -> wrist: the forearm continues this way
    if np.linalg.norm(d) > 1e-6:
        far = px[0] + d / np.linalg.norm(d) * 2 * (w + h)
        cv2.line(mask, tuple(int(v) for v in np.round(px[0])), tuple(int(v) for v in np.round(far)), 255,
                 max(2, int(round(span / 3))))
    return True


def removal_mask(shape: tuple[int, int], hands: np.ndarray, pad: float, joints: np.ndarray | None = None) -> np.ndarray:
    """uint8 mask (H, W), 255 on each hand's padded box and forearm strip (or, with ``joints`` (K, 21, 2),
    its tight joint mask); NaN hands are skipped."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    tight = None if joints is None else np.asarray(joints, np.float64).reshape(-1, 21, 2)
    for k, (x, y, bw, bh, wx, wy, kx, ky) in enumerate(np.asarray(hands, np.float64).reshape(-1, 8)):
        if tight is not None and joint_mask(mask, tight[k]):
            continue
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


def remove_hands(image: np.ndarray, hands: np.ndarray, pad: float = 0.25, radius: int = 5,
                 joints: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB with ``hands`` (K, 8) inpainted (tightly, where ``joints`` (K, 21, 2) are given);
    the input is not changed."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise FeaturesError(f"remove_hands: expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    if pad < 0:
        raise FeaturesError(f"remove_hands: pad={pad} must be >= 0")
    mask = removal_mask(image.shape[:2], hands, pad, joints)
    if not mask.any():
        return image.copy()
    return cv2.inpaint(np.ascontiguousarray(image), mask, radius, cv2.INPAINT_TELEA)
