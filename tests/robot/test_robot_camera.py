"""The robot camera's pose range: sampled poses fall in it, others do not."""

import numpy as np
import pytest

from palmcast.world import robot_camera as rc


def test_nominal_and_samples_in_range() -> None:
    rng = np.random.default_rng(0)
    poses = [rc.nominal_pose()] + [rc.sample_pose(rng) for _ in range(200)]
    for pose in poses:
        r = pose.rotation()
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        assert rc.pose_in_range(np.array(pose.position), r[:, 2])


def test_camera_looks_at_target_with_image_y_down() -> None:
    pose = rc.nominal_pose()
    r = pose.rotation()
    c = np.array(pose.position)
    # the look-at point projects to the image centre, the world up is image-up (y < 0)
    p_cam = r.T @ (np.array(pose.look_at) - c)
    assert p_cam[2] > 0 and abs(p_cam[0]) < 1e-9 and abs(p_cam[1]) < 1e-9
    up_cam = r.T @ np.array([0.0, 0.0, 1.0])
    assert up_cam[1] < 0


@pytest.mark.parametrize(
    "position,forward",
    [
        (np.array([0.3, 0.1, 0.5]), None),  # egocentric: too close
        (np.array([0.9, -0.6, 1.2]), None),  # too high
        (np.array([-0.9, -0.3, 0.6]), None),  # behind the workspace, from the robot's side
        (np.array([0.85, -0.7, 0.6]), np.array([1.0, 0.0, 0.0])),  # looks away
    ],
)
def test_out_of_range(position: np.ndarray, forward: np.ndarray | None) -> None:
    f = -position if forward is None else forward
    assert not rc.pose_in_range(position, f)


def test_errors_name_the_file() -> None:
    with pytest.raises(rc.RobotCameraError, match="robot_camera.py"):
        rc.look_at_rotation(np.zeros(3), np.zeros(3))
