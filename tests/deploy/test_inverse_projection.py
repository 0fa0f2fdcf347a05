"""Inverse projection: known 3D palm poses → rows h → back to 3D, under a millimetre."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.inverse_projection import (
    CameraCalibration,
    depth_at,
    image_scale,
    inverse_project,
    project_palm,
    rays_on_plane,
)
from palmcast.world.robot_camera import nominal_pose


def _calib(width: int = 320, height: int = 240) -> CameraCalibration:
    pose = nominal_pose().in_base()
    t = np.eye(4)
    t[:3, :3] = pose.rotation()
    t[:3, 3] = pose.position
    f = (height / 2) / np.tan(np.deg2rad(45.0) / 2)
    k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return CameraCalibration(k, (width, height), t)


def _palm_path(rng: np.random.Generator, z0: float) -> tuple[np.ndarray, np.ndarray]:
    start = np.array([rng.uniform(0.35, 0.7), rng.uniform(-0.25, 0.25), z0])
    steps = rng.normal(0.0, 0.04, size=(6, 3))
    pts = np.vstack([start, start + np.cumsum(steps, axis=0)])  # (7, 3)
    rots = Rotation.random(7, random_state=int(rng.integers(1 << 30))).as_matrix()
    return pts, rots


@pytest.mark.parametrize("seed", range(5))
def test_round_trip_table_rule_below_1mm(seed: int) -> None:
    rng = np.random.default_rng(seed)
    calib = _calib()
    pts, rots = _palm_path(rng, 0.0)  # the first palm point on the table top
    h = project_palm(pts, rots, calib)
    back = inverse_project(h, calib, "table")
    assert np.abs(back.points_base - pts).max() < 1e-3
    np.testing.assert_allclose(back.rotations_base, rots, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_round_trip_depth_rule_below_1mm(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    calib = _calib()
    pts, rots = _palm_path(rng, rng.uniform(0.05, 0.3))  # a handle above the table
    h = project_palm(pts, rots, calib)
    z_cam = ((pts[0] - calib.centre) @ calib.rotation)[2]
    depth = np.full((240, 320), z_cam + 0.5, np.float32)
    u, v = h[0, 0] * 320, h[0, 1] * 240
    depth[int(round(v)), int(round(u))] = z_cam  # the nearest surface at the palm pixel
    back = inverse_project(h, calib, "depth", depth)
    assert np.abs(back.points_base - pts).max() < 1e-3


def test_scale_gives_depth_ratio() -> None:
    z = np.array([0.8, 1.0, 1.6])
    s = image_scale(z, 290.0, 320)
    np.testing.assert_allclose(s[0] / s, z / z[0])


def test_rays_on_plane_hits_the_plane() -> None:
    calib = _calib()
    pts, rots = _palm_path(np.random.default_rng(3), 0.12)
    pts[:, 2] = 0.12
    h = project_palm(pts, rots, calib)
    np.testing.assert_allclose(rays_on_plane(h, calib, 0.12), pts, atol=1e-9)


def test_depth_at_takes_nearest_valid() -> None:
    d = np.full((10, 10), 2.0, np.float32)
    d[5, 5] = 0.0  # invalid
    d[4, 6] = 1.5
    assert depth_at(d, 5.2, 4.9, window=1) == pytest.approx(1.5)
    with pytest.raises(DeployInputError, match="outside"):
        depth_at(d, 20, 3)


def test_bad_inputs_name_the_file() -> None:
    calib = _calib()
    with pytest.raises(DeployInputError, match="inverse_projection.py.*\\(T, 8\\)"):
        inverse_project(np.zeros((7, 6)), calib, "table")
    h = np.tile([0.5, 0.5, 0.1, 0, 0, 0, 0, 0], (7, 1))
    with pytest.raises(DeployInputError, match="depth_rule: 'guess' is not one of surface, table, depth"):
        inverse_project(h, calib, "guess")
    with pytest.raises(DeployInputError, match="needs a depth image"):
        inverse_project(h, calib, "depth")
    up = h.copy()
    up[0, 1] = -2.0  # far above the horizon: the ray misses the table
    with pytest.raises(DeployInputError, match="does not meet the table"):
        inverse_project(up, calib, "table")
    with pytest.raises(DeployInputError, match="4x4"):
        CameraCalibration(np.eye(3), (320, 240), np.eye(3))


def test_calibration_from_mapping() -> None:
    c = _calib()
    d = {"K": c.K.tolist(), "image_size": [320, 240], "camera_to_base": c.camera_to_base.tolist()}
    assert np.allclose(CameraCalibration.from_mapping(d).K, c.K)
    with pytest.raises(DeployInputError, match="lacks"):
        CameraCalibration.from_mapping({"K": d["K"]})


@pytest.mark.parametrize("seed", range(3))
def test_surface_rule_puts_the_contact_row_on_the_surface_not_the_first(seed: int) -> None:
    # a hand in the air at row 1 (the depth image shows a wall 0.5 m behind it), touching a
    # surface at row 3; the depth rule would put row 1 on the wall, the surface rule recovers the path
    rng = np.random.default_rng(200 + seed)
    calib = _calib()
    pts, rots = _palm_path(rng, rng.uniform(0.1, 0.3))
    h = project_palm(pts, rots, calib)
    z_cam = (pts - calib.centre) @ calib.rotation[:, 2]  # (T,) camera depths
    depth = np.full((240, 320), float(z_cam.max()) + 0.5, np.float32)  # everything behind the hand
    u, v = h[2, 0] * 320, h[2, 1] * 240
    depth[int(round(v)), int(round(u))] = z_cam[2]  # the touched surface, at row 3's pixel
    back = inverse_project(h, calib, "surface", depth, surface_rows=3)
    assert np.abs(back.points_base - pts).max() < 1e-3
    wrong = inverse_project(h, calib, "depth", depth)
    assert np.abs(wrong.points_base - pts).max() > 0.1


def test_surface_rule_leaves_later_rows_out_and_needs_a_valid_pixel() -> None:
    rng = np.random.default_rng(7)
    calib = _calib()
    pts, rots = _palm_path(rng, 0.2)
    h = project_palm(pts, rots, calib)
    z_cam = (pts - calib.centre) @ calib.rotation[:, 2]
    depth = np.full((240, 320), float(z_cam.max()) + 0.5, np.float32)
    u, v = h[0, 0] * 320, h[0, 1] * 240
    depth[int(round(v)), int(round(u))] = z_cam[0]
    u6, v6 = h[6, 0] * 320, h[6, 1] * 240
    depth[int(round(v6)), int(round(u6))] = 0.05  # a near surface at row 7 (an object being pushed)
    assert np.abs(inverse_project(h, calib, "surface", depth, surface_rows=3).points_base - pts).max() < 1e-3
    assert np.abs(inverse_project(h, calib, "surface", depth).points_base - pts).max() > 0.05  # all rows: bound by row 7
    with pytest.raises(DeployInputError, match="surface"):
        inverse_project(h, calib, "surface", np.zeros((240, 320), np.float32), surface_rows=3)
    with pytest.raises(DeployInputError, match="needs a depth image"):
        inverse_project(h, calib, "surface", None)


def test_execute_params_refuse_unknown_grasp_and_negative_surface_rows() -> None:
    from palmcast.deploy.execute import ExecuteParams

    assert ExecuteParams(depth_rule="surface", surface_rows=3, grasp_at="reach").grasp_at == "reach"
    with pytest.raises(DeployInputError, match="grasp_at: 'sometimes' is not one of first, reach"):
        ExecuteParams(grasp_at="sometimes")
    with pytest.raises(DeployInputError, match="surface_rows: -1 must be an int >= 0"):
        ExecuteParams(surface_rows=-1)
    with pytest.raises(DeployInputError, match="depth_rule: 'wall' is not one of surface, table, depth"):
        ExecuteParams(depth_rule="wall")


def test_execute_defaults_are_the_study_deploy_setting() -> None:
    # one default per parameter: the study's (pipeline.yaml states the same values for readers)
    from palmcast.deploy.execute import ExecuteParams

    d = ExecuteParams()
    assert (d.depth_rule, d.surface_rows, d.grasp_at) == ("surface", 3, "reach")
