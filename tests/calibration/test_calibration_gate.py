"""The gate: a camera moved or turned after calibration fails, naming the figure."""

from __future__ import annotations

import math

import pytest
from calib_scenes import render_capture

from palmcast.calibration import (
    CalibrationGateError,
    CalibrationInputError,
    Thresholds,
    enforce,
    evaluate,
    verify,
)


def _verify(calibration, rig, board, shift=(0.0, 0.0, 0.0), turn=(0.0, 0.0, 0.0)):
    moved = rig.moved(shift, turn)
    fresh = render_capture(moved, board, 0, known_from=rig)  # boards stay where they were
    return evaluate(verify(calibration, fresh), Thresholds())


def test_unmoved_camera_passes(calibration, rig, board):
    result = _verify(calibration, rig, board)
    assert result.passed, result.failures
    assert result.figures["verify_position_m"] < 1e-6


@pytest.mark.parametrize("shift", [(0.02, 0.0, 0.0), (0.0, 0.0, 0.02)])
def test_camera_moved_2cm_fails_naming_position(calibration, rig, board, shift):
    result = _verify(calibration, rig, board, shift=shift)
    assert not result.passed
    assert result.figures["verify_position_m"] == pytest.approx(0.02, abs=0.002)
    with pytest.raises(CalibrationGateError, match=r"verify_position_m \(camera position moved") as exc:
        enforce(result, "calibrate")
    assert "\n" not in str(exc.value)
    assert "exceeds 1 cm" in str(exc.value)


@pytest.mark.parametrize("turn", [(2.0, 0.0, 0.0), (0.0, 0.0, 2.0)])
def test_camera_turned_2deg_fails_naming_rotation(calibration, rig, board, turn):
    result = _verify(calibration, rig, board, turn=turn)
    assert result.figures["verify_rotation_deg"] == pytest.approx(2.0, abs=0.2)
    with pytest.raises(CalibrationGateError, match=r"verify_rotation_deg .* exceeds 1 deg"):
        enforce(result)


def test_raising_the_camera_shows_in_the_table_check(calibration, rig, board):
    result = _verify(calibration, rig, board, shift=(0.0, 0.0, 0.02))
    assert result.figures["verify_table_offset_m"] == pytest.approx(-0.02, abs=0.003)
    assert any(f.startswith("verify_table_offset_m") for f in result.failures)


def test_thresholds_are_parameters():
    figures = {"intrinsics_rms_px": 0.3, "truth_position_m": 0.004}
    assert evaluate(figures, Thresholds()).passed
    strict = evaluate(figures, Thresholds(reprojection_px=0.2, position_m=0.003))
    assert len(strict.failures) == 2
    assert strict.limits == {"intrinsics_rms_px": 0.2, "truth_position_m": 0.003}


def test_nan_figure_fails():
    assert not evaluate({"table_tilt_deg": math.nan}, Thresholds()).passed


def test_bad_thresholds_and_figures_are_one_line_errors():
    with pytest.raises(CalibrationInputError, match="^position_m: must be a positive number, got -1.0$"):
        Thresholds(position_m=-1.0)
    with pytest.raises(CalibrationInputError, match=r"^thresholds\.position_m: must be a positive number"):
        Thresholds.from_dict({"position_m": -1.0})
    with pytest.raises(CalibrationInputError, match=r"^thresholds: unknown parameter \['pos'\]; valid"):
        Thresholds.from_dict({"pos": 0.01})
    with pytest.raises(CalibrationInputError, match="unknown figures"):
        evaluate({"wobble": 1.0}, Thresholds())
