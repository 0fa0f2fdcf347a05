"""Shared, session-scoped calibration fixtures: a nominal robot camera and one capture."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from palmcast.calibration import (  # noqa: E402
    BoardRenderer,
    BoardSpec,
    CameraRig,
    calibrate,
    known_board_poses,
    minimal_scene,
    sample_view_poses,
    simulate_capture,
)
from palmcast.calibration.board_scene import CAMERA_NAME, TABLE_NAME  # noqa: E402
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


def render_capture(rig: CameraRig, board: BoardSpec, views: int, known_from: CameraRig,
                   seed: int = 0):
    """A capture in the minimal scene; known boards are placed in front of ``known_from``."""
    model = minimal_scene(rig, board).compile()
    with BoardRenderer(model, board, CAMERA_NAME, rig.image_size) as renderer:
        poses = sample_view_poses(rig, board, views, np.random.default_rng(seed), (0.25, 0.5))
        return simulate_capture(renderer, poses, known_board_poses(known_from, board), [TABLE_NAME])


@pytest.fixture(scope="session")
def capture(rig: CameraRig, board: BoardSpec):
    """18 views (the stage's default), the four default known boards, the table."""
    return render_capture(rig, board, 18, rig)


@pytest.fixture(scope="session")
def calibration(capture, board: BoardSpec):
    return calibrate(capture, board)
