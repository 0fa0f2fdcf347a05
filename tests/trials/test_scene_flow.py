"""The scene-flow baseline finds the moving object's 3D motion on a synthetic RGB-D pair."""

import numpy as np
import pytest

from palmcast.deploy.inverse_projection import CameraCalibration, inverse_project
from palmcast.trials.scene_flow import (
    FlowParams,
    SceneFlowError,
    estimate,
    horizontal_grasp,
    scene_flow_trajectory,
)

W, H = 160, 120
K = np.array([[150.0, 0, (W - 1) / 2], [0, 150.0, (H - 1) / 2], [0, 0, 1]])


def _texture(seed: int, size: int = 256) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 255, (size // 8, size // 8)).astype(np.float32)
    return cv2.resize(t, (size, size), interpolation=cv2.INTER_CUBIC)


def _sample(tex: np.ndarray, x: np.ndarray, y: np.ndarray, scale: float) -> np.ndarray:
    import cv2

    n = tex.shape[0]
    return cv2.remap(tex, (x * scale + n / 2).astype(np.float32), (y * scale + n / 2).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def render(centre: np.ndarray, half: float = 0.12, z_back: float = 1.6):
    """A textured fronto-parallel square at ``centre`` (camera frame) over a textured wall."""
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    rx, ry = (uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1]
    fx, fy = rx * centre[2] - centre[0], ry * centre[2] - centre[1]
    fg = (np.abs(fx) < half) & (np.abs(fy) < half)
    grey = np.where(fg, _sample(_texture(1), fx, fy, 120), _sample(_texture(2), rx * z_back, ry * z_back, 90))
    depth = np.where(fg, centre[2], z_back).astype(np.float32)
    rgb = np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    return rgb, depth


@pytest.mark.parametrize("motion", [(0.05, 0.0, 0.0), (0.0, -0.04, 0.0), (0.0, 0.0, -0.08), (0.03, 0.02, -0.05)])
def test_recovers_the_motion_direction(motion):
    c0 = np.array([0.05, 0.02, 1.0])
    m = np.array(motion)
    rgb0, d0 = render(c0)
    rgb1, d1 = render(c0 + m)
    sf = estimate(rgb0, rgb1, d0, d1, K)
    assert sf.found and sf.inliers > 100
    cos = float(sf.motion @ m / (np.linalg.norm(sf.motion) * np.linalg.norm(m)))
    assert cos > 0.95, (sf.motion, m)
    assert np.linalg.norm(sf.motion) == pytest.approx(np.linalg.norm(m), rel=0.35)
    assert np.linalg.norm(sf.start - c0) < 0.08
    # The region is the square, not the wall.
    square = (d0 < 1.5).mean()
    assert 0.5 * square < sf.mask.mean() < 1.5 * square
    assert (sf.mask & ((d0 < 1.5) | (d1 < 1.5))).sum() > 0.8 * sf.mask.sum()  # edges bleed a few px


def test_static_scene_has_no_motion():
    rgb, d = render(np.array([0.0, 0.0, 1.0]))
    sf = estimate(rgb, rgb, d, d, K)
    assert not sf.found and np.all(sf.motion == 0)


def test_deterministic():
    c0 = np.array([0.0, 0.0, 1.0])
    (rgb0, d0), (rgb1, d1) = render(c0), render(c0 + [0.04, 0, 0])
    a = estimate(rgb0, rgb1, d0, d1, K)
    b = estimate(rgb0, rgb1, d0, d1, K)
    assert np.array_equal(a.motion, b.motion) and np.array_equal(a.mask, b.mask)


def test_trajectory_moves_the_tcp_along_the_motion():
    # Camera 1 m behind and above the base looking forward-down; motion in the camera frame.
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera axes in the base frame
    tilt = np.array([[1, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]])
    T = np.eye(4)
    T[:3, :3] = R @ tilt
    T[:3, 3] = [-0.3, 0.0, 0.7]
    calib = CameraCalibration(K, (W, H), T)
    c0 = np.array([0.02, 0.03, 1.0])
    m = np.array([0.04, 0.0, -0.06])
    rgb0, d0 = render(c0)
    rgb1, d1 = render(c0 + m)
    sf = estimate(rgb0, rgb1, d0, d1, K)
    h = scene_flow_trajectory(sf, calib, horizon=7)
    assert h.shape == (7, 8)
    # Deploy's inverse projection of the rows (exact depth from the first row) recovers palm points;
    # the TCP moves along the true motion expressed in the base frame.
    from palmcast.deploy.gripper import tcp_from_palm
    from palmcast.deploy.inverse_projection import image_scale

    z1 = 2 * K[0, 0] / (h[0, 2] * W)
    assert image_scale(z1, K[0, 0], W) == pytest.approx(h[0, 2])
    depth_img = np.full((H, W), z1, np.float32)
    palm = inverse_project(h, calib, depth_rule="depth", depth_image=depth_img, depth_window=0)
    tcp = np.array([tcp_from_palm(p, r)[0] for p, r in zip(palm.points_base, palm.rotations_base, strict=True)])
    step = tcp[-1] - tcp[0]
    true = T[:3, :3] @ m
    assert float(step @ true / (np.linalg.norm(step) * np.linalg.norm(true))) > 0.95
    assert np.allclose(np.diff(tcp, axis=0), step / 6, atol=1e-6)


def test_horizontal_grasp_is_a_rotation():
    r = horizontal_grasp(np.array([0.5, 0.2, 0.3]))
    assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
    assert r[2, 2] == 0.0 and r[:, 1] @ [0, 0, 1] == 1.0


def test_bad_inputs_say_what_is_valid():
    rgb, d = render(np.array([0.0, 0.0, 1.0]))
    with pytest.raises(SceneFlowError, match="uint8"):
        estimate(rgb.astype(float), rgb, d, d, K)
    with pytest.raises(SceneFlowError, match="sizes differ"):
        estimate(rgb, rgb, d[:10], d, K)
    with pytest.raises(SceneFlowError, match="min_motion"):
        FlowParams(min_motion=0.0)
