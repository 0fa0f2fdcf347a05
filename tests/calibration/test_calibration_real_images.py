"""The real-camera path: a folder of images and a board pose file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from calib_scenes import render_capture

from palmcast.calibration import (
    BoardDetectionError,
    CalibrationInputError,
    calibrate,
    load_capture,
    pose_difference,
    read_board_spec,
    write_capture,
)
from palmcast.calibration.intrinsics import intrinsics_error


@pytest.fixture(scope="module")
def folder(tmp_path_factory, rig, board):
    path = tmp_path_factory.mktemp("real")
    write_capture(render_capture(rig, board, 10, rig, seed=3), path, board)
    return path


def test_folder_calibrates_like_simulation(folder, rig):
    capture = load_capture(folder)
    assert len(capture.views) == 10 and len(capture.known) == 4 and capture.table is not None
    result = calibrate(capture, read_board_spec(folder))
    assert max(intrinsics_error(result.K, rig.K).values()) < 0.01
    position, rotation = pose_difference(result.T_base_cam, rig.T_base_cam)
    assert position < 0.005 and rotation < 0.5
    assert abs(result.figures["table_offset_m"]) < 0.005


def test_missing_folder(tmp_path):
    with pytest.raises(CalibrationInputError, match="calibration image folder not found"):
        load_capture(tmp_path / "nope")


def test_missing_pose_file(tmp_path):
    (tmp_path / "intrinsics").mkdir()
    with pytest.raises(CalibrationInputError, match="board pose file not found"):
        load_capture(tmp_path)


def _copy(folder, tmp_path):
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(folder, dst)
    return dst


def test_unreadable_image(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    (dst / "intrinsics" / "view_000.png").write_bytes(b"not a png")
    with pytest.raises(CalibrationInputError, match=r"view_000\.png: unreadable image"):
        load_capture(dst)


def test_bad_pose_matrix(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    data = json.loads((dst / "board_poses.json").read_text())
    data["poses"]["known_00.png"] = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    (dst / "board_poses.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationInputError, match="known_00.png: pose is not a rigid transform"):
        load_capture(dst)


def test_too_few_detections(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    blank = np.full((240, 320, 3), 200, np.uint8)
    import cv2

    for path in sorted((dst / "intrinsics").glob("*.png"))[:6]:
        cv2.imwrite(str(path), blank)
    with pytest.raises(BoardDetectionError, match=r"found in 4 of 10 views, need at least 6") as exc:
        calibrate(load_capture(dst), read_board_spec(dst))
    assert "\n" not in str(exc.value)


def test_board_missing_from_known_image(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    import cv2

    cv2.imwrite(str(dst / "known" / "known_01.png"), np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(BoardDetectionError, match=r"known_01\.png: fewer than 6 ChArUco corners"):
        calibrate(load_capture(dst), read_board_spec(dst))


def test_image_size_mismatch(folder, tmp_path):
    dst = _copy(folder, tmp_path)
    import cv2

    cv2.imwrite(str(dst / "intrinsics" / "view_005.png"), np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(CalibrationInputError, match=r"view_005.png: image is 100x100, expected 320x240"):
        load_capture(dst)
