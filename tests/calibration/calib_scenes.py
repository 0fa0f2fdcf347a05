"""Rendering helpers shared by the calibration tests (unique module name on sys.path)."""

from __future__ import annotations

import numpy as np  # noqa: E402

from palmcast.calibration import (  # noqa: E402
    BoardCapture,
    BoardRenderer,
    BoardSpec,
    CameraRig,
    known_board_poses,
    minimal_scene,
    sample_view_poses,
    simulate_capture,
)
from palmcast.calibration.board_scene import CAMERA_NAME, TABLE_NAME  # noqa: E402


def render_capture(rig: CameraRig, board: BoardSpec, views: int, known_from: CameraRig,
                   seed: int = 0) -> BoardCapture:
    """A capture in the minimal scene; known boards are placed in front of ``known_from``."""
    model = minimal_scene(rig, board).compile()
    with BoardRenderer(model, board, CAMERA_NAME, rig.image_size) as renderer:
        poses = sample_view_poses(rig, board, views, np.random.default_rng(seed), (0.25, 0.5))
        return simulate_capture(renderer, poses, known_board_poses(known_from, board), [TABLE_NAME])
