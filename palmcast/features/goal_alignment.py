"""Warp a clip's goal (last) frame into its first frame's view, so that their tokens line up.

At deployment the robot's camera is fixed: the goal image is taken from the same pose
as the first image, and a token of f_g sits over the same part of the scene as the
token of f_1 at that position. In a human video the head moves over the clip's two
seconds, and the goal frame is seen from elsewhere. Chaining frame-to-frame
homographies through the clip (`palmcast.data.egomotion`, the labels stage's ego-motion,
hands masked out) and warping the last frame by H_{1←T} makes training match
deployment. Measured on smoke's hand-free renders, a 3x3 convolutional probe reading
|f_g − f_1| locates the start cell better than the position prior once the goal
frame is warped (1.15–1.25 against 1.47 nats): what changed points at the object.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from palmcast.data.egomotion import EgoMotionConfig, chain_to_first
from palmcast.features.hand_removal import removal_mask


def align_goal(frames: Sequence[np.ndarray], hands: np.ndarray | None = None, pad: float = 0.25,
               goal: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """The last of ``frames`` (each (H, W, 3) uint8) warped into the first frame's view.

    ``hands`` (T, 2, 8), labels' hand boxes, are left out of the homography fits;
    ``goal`` replaces the last frame as the image to warp (e.g. with its hands removed).
    Returns (image, True), or (the unwarped image, False) where the chain breaks.
    """
    image = frames[-1] if goal is None else goal
    masks = None
    if hands is not None:
        masks = [255 - removal_mask(f.shape[:2], h, pad) for f, h in zip(frames, hands, strict=True)]
    hs, ok = chain_to_first(list(frames), EgoMotionConfig(), masks)
    if not ok[-1]:
        return image, False
    h, w = frames[0].shape[:2]
    return cv2.warpPerspective(image, hs[-1], (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), True
