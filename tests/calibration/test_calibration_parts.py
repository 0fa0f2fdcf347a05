"""Unit tests of the pieces: board, texture mapping, table plane, calibration.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from palmcast.calibration import (
    BoardDetector,
    BoardRenderer,
    BoardSpec,
    CalibrationInputError,
    CameraRig,
    board_image,
    check_table_plane,
    estimate_camera_to_base,
    load_calibration,
    minimal_scene,
    pose_difference,
)
from palmcast.calibration.board_scene import CAMERA_NAME
from palmcast.calibration.extrinsics import BoardObservation, invert_transform, make_transform
from palmcast.calibration.intrinsics import pinhole_matrix


def test_board_spec_validation_and_image():
    spec = BoardSpec()
    assert spec.size == pytest.approx((0.28, 0.20)) and spec.num_corners == 24
    assert board_image(spec, 1000).shape == (200, 280)
    with pytest.raises(CalibrationInputError, match=r"need 0 < marker \(0.05\) < square"):
        BoardSpec(marker=0.05)
    with pytest.raises(CalibrationInputError, match="^dictionary: 'DICT_9X9' is not one of DICT_"):
        BoardSpec(dictionary="DICT_9X9")


def test_texture_mapping_matches_the_board_frame(board):
    """A board 0.5 m straight ahead, axes aligned with the camera: PnP with the true K
    must find the board origin at (−W/2, −H/2, 0.5) and no rotation."""
    rig = CameraRig(np.eye(4), 45.0, 320, 240)
    model = minimal_scene(rig, board).compile()
    w, h = board.size
    T_base_board = make_transform(np.eye(3), [-w / 2, -h / 2, 0.5])
    with BoardRenderer(model, board, CAMERA_NAME, rig.image_size) as renderer:
        image = renderer.rgb(T_base_board)
    det = BoardDetector(board).require(image, "ahead")
    assert len(det.ids) == 24
    obs = BoardObservation(det, np.eye(4))  # base = board frame: PnP gives T_board_cam
    T_board_cam = estimate_camera_to_base([obs], rig.K, np.zeros(5)).T_base_cam
    position, rotation = pose_difference(invert_transform(T_board_cam), T_base_board)
    assert position < 0.002 and rotation < 0.2


def test_table_plane_figures_on_a_synthetic_plane():
    """Depth of the plane z = 0 seen by a camera 1 m up looking straight down."""
    K = pinhole_matrix(45.0, 64, 48)
    R = np.diag([1.0, -1.0, -1.0])  # camera z = −base z (down), y = −base y
    T = make_transform(R, [0.0, 0.0, 1.0])
    depth = np.ones((48, 64), np.float32)
    mask = np.ones((48, 64), bool)
    good = check_table_plane(depth, mask, K, np.zeros(5), T, min_points=10)
    assert abs(good.offset_m) < 1e-9 and good.tilt_deg < 1e-6
    higher = check_table_plane(depth, mask, K, np.zeros(5), make_transform(R, [0, 0, 1.02]),
                               min_points=10)
    assert higher.offset_m == pytest.approx(0.02)
    with pytest.raises(CalibrationInputError, match="table pixels with depth, need at least 100"):
        check_table_plane(depth, np.zeros_like(mask), K, np.zeros(5), T)


def test_calibration_json_round_trip(tmp_path, calibration):
    path = tmp_path / "calibration.json"
    calibration.save(path)
    back = load_calibration(path)
    assert np.array_equal(back.K, calibration.K)
    assert np.array_equal(back.T_base_cam, calibration.T_base_cam)
    assert back.figures == calibration.figures and back.board == calibration.board


def test_calibration_json_errors(tmp_path):
    with pytest.raises(CalibrationInputError, match="calibration file not found"):
        load_calibration(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(CalibrationInputError, match="not valid JSON"):
        load_calibration(bad)
    bad.write_text(json.dumps({"K": np.eye(3).tolist()}))
    with pytest.raises(CalibrationInputError, match="missing key 'dist'"):
        load_calibration(bad)
