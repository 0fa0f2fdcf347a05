"""Goal alignment: the goal frame of a panning camera is warped back into the first frame's view."""

from __future__ import annotations

import cv2
import numpy as np

from palmcast.features.goal_alignment import align_goal


def _pan(shift_px: float, base: np.ndarray) -> np.ndarray:
    """The scene seen by a camera panned ``shift_px`` to the right (the image moves left)."""
    m = np.float32([[1, 0, -shift_px], [0, 1, 0]])
    return cv2.warpAffine(base, m, (base.shape[1], base.shape[0]), borderMode=cv2.BORDER_REFLECT)


def _scene() -> np.ndarray:
    rng = np.random.default_rng(0)
    small = rng.integers(0, 255, (32, 56, 3), dtype=np.uint8)
    img = cv2.resize(small, (224, 128), interpolation=cv2.INTER_CUBIC)  # texture the tracker can follow
    return cv2.GaussianBlur(img, (3, 3), 0)


def test_goal_of_a_panning_camera_lands_on_the_first_view():
    base = _scene()
    frames = [_pan(s, base) for s in (0, 4, 8, 12)]
    warped, ok = align_goal(frames)
    assert ok
    inner = (slice(10, 118), slice(10, 200))  # away from the borders the pan brings in
    before = np.abs(frames[-1][inner].astype(int) - frames[0][inner].astype(int)).mean()
    after = np.abs(warped[inner].astype(int) - frames[0][inner].astype(int)).mean()
    assert after < 0.2 * before


def test_hands_are_left_out_of_the_fit_and_a_broken_chain_keeps_the_goal():
    base = _scene()
    frames = [_pan(s, base) for s in (0, 4, 8, 12)]
    for f in frames:  # a 'hand' that moves with the camera, not with the scene
        f[40:90, 90:140] = (230, 180, 150)
    hands = np.full((4, 2, 8), np.nan)
    hands[:, 0, :4] = [90 / 224, 40 / 128, 50 / 224, 50 / 128]
    warped, ok = align_goal(frames, hands, pad=0.1)
    assert ok
    keep = np.ones(base.shape[:2], bool)
    keep[30:100, 70:160] = False  # the hand and where it was warped from
    keep[:, :10] = keep[:, 200:] = False
    err = np.abs(warped.astype(int) - frames[0].astype(int)).mean(-1)[keep].mean()
    assert err < 12
    flat = [np.full((128, 224, 3), 128, np.uint8)] * 3  # nothing to track
    goal = np.zeros((128, 224, 3), np.uint8)
    out, ok = align_goal(flat, goal=goal)
    assert not ok and out is goal
