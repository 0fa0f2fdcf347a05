"""Gap filling, rejections and ego-motion homographies."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from palmcast.data.egomotion import (
    chain_to_first,
    hand_mask,
    pair_homography,
    rotation_from_homography,
    scale_homography,
)
from palmcast.geometry import angle_deg, exp_so3
from palmcast.hands import TrajectoryConfig, TrajectoryError, build_track


def line(T: int = 7) -> np.ndarray:
    t = np.linspace(0, 1, T)
    h = np.zeros((T, 8))
    h[:, 0], h[:, 1] = 0.3 + 0.2 * t, 0.5 - 0.1 * t
    h[:, 2] = 0.2 * np.exp(0.5 * t)
    h[:, 3], h[:, 4] = 0.1 * t, -0.05 * t
    h[:, 7] = 0.6 * t  # rotation about z growing linearly: slerp recovers it exactly
    return h


def test_interior_gap_is_interpolated_exactly_on_a_geodesic() -> None:
    h = line()
    det = np.array([1, 1, 0, 0, 1, 1, 1], bool)
    noisy = h.copy()
    noisy[~det] = 99.0  # ignored
    track = build_track(noisy, det, TrajectoryConfig(max_gap=2))
    assert track.reason is None and np.array_equal(track.detected, det)
    assert np.allclose(track.poses, h, atol=1e-9)


def test_end_gaps_hold_the_nearest_detection() -> None:
    h = line()
    det = np.array([0, 1, 1, 1, 1, 1, 0], bool)
    track = build_track(h, det, TrajectoryConfig())
    assert np.allclose(track.poses[0], h[1]) and np.allclose(track.poses[6], h[5])


@pytest.mark.parametrize(
    ("det", "cfg", "reason"),
    [
        ([0] * 7, TrajectoryConfig(), "hand_never_visible"),
        ([1, 0, 0, 0, 0, 1, 1], TrajectoryConfig(max_missing=3), "too_many_missing"),
        ([1, 0, 0, 0, 1, 1, 1], TrajectoryConfig(max_gap=2, max_missing=3), "gap_too_long"),
    ],
)
def test_rejections(det: list[int], cfg: TrajectoryConfig, reason: str) -> None:
    track = build_track(line(), np.array(det, bool), cfg)
    assert track.reason == reason and track.poses is None and track.detail


def test_implausible_jumps() -> None:
    for dim, value in ((0, 0.9), (2, 5.0), (6, 2.5)):
        h = line()
        h[4, dim] = value
        track = build_track(h, np.ones(7, bool), TrajectoryConfig())
        assert track.reason == "implausible_jump", dim
        assert "between frames 4 and 5" in track.detail


def test_bad_config() -> None:
    with pytest.raises(TrajectoryError, match="max_gap=-1"):
        TrajectoryConfig(max_gap=-1)
    with pytest.raises(TrajectoryError, match="max_step_xy=0"):
        TrajectoryConfig(max_step_xy=0)


def texture(seed: int = 3, size: tuple[int, int] = (256, 192)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), size, interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (3, 3), 0)


def test_homography_chain_recovers_camera_motion() -> None:
    base = texture()
    h, w = base.shape[:2]
    steps = [np.array([[1, 0, 3.0 * t], [0, 1, -2.0 * t], [0, 0, 1]]) for t in range(1, 5)]
    # frame t = base warped so that a frame-1 point p appears at steps[t] p
    frames = [base] + [cv2.warpPerspective(base, s, (w, h)) for s in steps]
    chain, ok = chain_to_first(frames)
    assert ok.all()
    for t, s in enumerate(steps, start=1):
        est = chain[t] @ np.array([128.0, 96.0, 1.0])
        true = np.linalg.inv(s) @ np.array([128.0, 96.0, 1.0])
        assert np.linalg.norm(est[:2] / est[2] - true[:2]) < 0.5, t
    blank = np.zeros_like(base)
    causes: dict[int, str] = {}
    _, ok = chain_to_first([base, base, blank, base], causes=causes)
    assert ok.tolist() == [True, True, False, False]
    assert list(causes) == [2] and causes[2].startswith("tracking: 0 corners < min_inliers 12; ORB: ")
    # still: the camera is taken as still across each failed pair and the chain goes on
    moved = cv2.warpPerspective(base, steps[0], (w, h))
    causes = {}
    chain, ok = chain_to_first([base, blank, base, moved], still=True, causes=causes)
    assert sorted(causes) == [1, 2] and ok.tolist() == [True, False, False, False]
    assert np.allclose(chain[1], np.eye(3)) and np.allclose(chain[2], np.eye(3))
    est = chain[3] @ np.array([128.0, 96.0, 1.0])
    assert np.linalg.norm(est[:2] / est[2] - (np.linalg.inv(steps[0]) @ [128.0, 96.0, 1.0])[:2]) < 0.5


def test_masked_region_is_ignored_and_scaling() -> None:
    base = texture(5)
    mask = hand_mask(base.shape[:2], [np.array([0.0, 0.0, 300.0, 300.0])])
    assert pair_homography(base, base, mask_a=mask, mask_b=mask) is None  # nothing left to match
    hh = np.array([[1, 0.01, 4], [0.0, 1, -3], [0, 0, 1]])
    full = scale_homography(hh, 0.5, 0.5)
    p_small = hh @ np.array([10.0, 20.0, 1.0])
    p_full = full @ np.array([20.0, 40.0, 1.0])
    assert np.allclose(p_full[:2] / p_full[2], 2 * p_small[:2] / p_small[2])


def test_rotation_from_a_pure_rotation_homography() -> None:
    k = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    r = exp_so3(np.array([0.02, -0.05, 0.03]))
    hmat = k @ r @ np.linalg.inv(k)
    assert angle_deg(rotation_from_homography(hmat * 2.5, k), r) < 1e-6
