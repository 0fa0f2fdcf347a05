"""The calibrate stage, called with a hand-built StageContext."""

from __future__ import annotations

import json

import numpy as np
import pytest
from calib_scenes import render_capture

from palmcast.calibration import (
    CalibrationGateError,
    CalibrationInputError,
    load_calibration,
    pose_difference,
    write_capture,
)
from palmcast.engine import StageContext
from stages import calibrate as stage

SMALL = {"source": "minimal", "views": 8}


def _run(tmp_path, params, inputs=None, name="out"):
    out = tmp_path / name / "calibration"
    ctx = StageContext("calibrate", params, inputs or {}, {"calibration": out}, tmp_path,
                       show_progress=False)
    stage.run(ctx)
    return out / "calibration.json", ctx


def test_robot_scene_default_settings_meet_targets(tmp_path):
    path, ctx = _run(tmp_path, {})
    data = json.loads(path.read_text())
    assert data["gate"]["passed"] and data["source"] == "robot"
    cal = load_calibration(path)
    K_true = np.asarray(data["true_K"])
    assert np.max(np.abs(cal.K - K_true)[[0, 1, 0, 1], [0, 1, 2, 2]] / K_true[[0, 1, 0, 1], [0, 1, 2, 2]]) < 0.01
    position, rotation = pose_difference(cal.T_base_cam, np.asarray(data["true_camera_to_base"]))
    assert position < 0.005 and rotation < 0.5
    assert data["image_size"] == [320, 240]
    assert set(data["limits"]) == set(data["figures"])
    assert ctx.metrics["gate_passed"] is True


def test_output_is_byte_identical_across_runs(tmp_path):
    a, _ = _run(tmp_path, SMALL, name="a")
    b, _ = _run(tmp_path, SMALL, name="b")
    assert a.read_bytes() == b.read_bytes()


def test_moved_camera_fails_the_stage(tmp_path):
    params = SMALL | {"verify_shift_m": [0.0, 0.02, 0.0]}
    with pytest.raises(CalibrationGateError, match=r"calibrate: gate failed: .*verify_position_m"):
        _run(tmp_path, params)
    assert not (tmp_path / "out" / "calibration" / "calibration.json").exists()


def test_folder_source(tmp_path, rig, board):
    folder = tmp_path / "images"
    write_capture(render_capture(rig, board, 8, rig, seed=5), folder, board)
    path, _ = _run(tmp_path, {"source": "folder"}, {"images": folder})
    data = json.loads(path.read_text())
    assert data["source"] == "folder" and data["gate"]["passed"]
    assert "truth_position_m" not in data["figures"]
    assert pose_difference(load_calibration(path).T_base_cam, rig.T_base_cam)[0] < 0.005


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"source": "camera"}, r"calibrate.source: 'camera' is not one of robot, minimal, folder"),
        ({"source": "minimal", "viewz": 3}, r"^calibrate: unknown parameter \['viewz'\]; valid: "),
        ({"source": "minimal", "views": 3}, r"^calibrate\.views: 3 is below settings.min_views=6$"),
        ({"source": "minimal", "thresholds": {"px": 1}}, r"^calibrate\.thresholds: unknown parameter \['px'\]"),
        ({"source": "minimal", "thresholds": {"position_m": -1}},
         r"^calibrate\.thresholds\.position_m: must be a positive number, got -1$"),
        ({"source": "minimal", "board": {"dictionary": "DICT_9"}},
         r"^calibrate\.board\.dictionary: 'DICT_9' is not one of "),
        ({"source": "folder"}, r"calibrate.inputs.images: source 'folder' needs it bound"),
    ],
)
def test_bad_params_are_one_line_errors(tmp_path, params, message):
    with pytest.raises(CalibrationInputError, match=message):
        _run(tmp_path, params)


def test_folder_missing(tmp_path):
    with pytest.raises(CalibrationInputError, match="none: calibration image folder not found"):
        _run(tmp_path, {"source": "folder"}, {"images": tmp_path / "none"})


def test_turned_camera_fails_the_stage_in_the_robot_world(tmp_path):
    with pytest.raises(CalibrationGateError, match=r"verify_rotation_deg .* exceeds 1 deg"):
        _run(tmp_path, {"verify_turn_deg": [0.0, 2.0, 0.0]})


def test_image_size_and_fov_are_params(tmp_path):
    from palmcast.calibration import pinhole_matrix

    path, _ = _run(tmp_path, SMALL | {"width": 480, "height": 360, "fovy": 50.0})
    cal = load_calibration(path)
    assert cal.image_size == (480, 360)
    K_true = pinhole_matrix(50.0, 480, 360)
    assert abs(cal.K[0, 0] - K_true[0, 0]) / K_true[0, 0] < 0.01
