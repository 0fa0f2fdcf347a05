"""Shared, session-scoped calibration fixtures: a nominal robot camera and one capture."""

from __future__ import annotations

import pytest  # noqa: E402
from calib_scenes import render_capture  # noqa: E402

from palmcast.calibration import (  # noqa: E402
    BoardSpec,
    CameraRig,
    calibrate,
)
from palmcast.world import robot_camera  # noqa: E402


@pytest.fixture(scope="session")
def board() -> BoardSpec:
    return BoardSpec()


@pytest.fixture(scope="session")
def rig() -> CameraRig:
    """The robot camera at its nominal pose, at its own fov and resolution."""
    pose = robot_camera.nominal_pose().in_base()
    return CameraRig.from_rotation(pose.position, pose.rotation(), robot_camera.FOVY_DEG,
                                   robot_camera.IMAGE_SIZE)


@pytest.fixture(scope="session")
def capture(rig: CameraRig, board: BoardSpec):
    """18 views (the stage's default), the four default known boards, the table."""
    return render_capture(rig, board, 18, rig)


@pytest.fixture(scope="session")
def calibration(capture, board: BoardSpec):
    return calibrate(capture, board)
