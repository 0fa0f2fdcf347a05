"""Calibration in simulation recovers the true camera (issue 7's targets)."""

from __future__ import annotations

import numpy as np

from palmcast.calibration import (
    BoardObservation,
    Thresholds,
    colmap_camera_to_base,
    estimate_camera_to_base,
    evaluate,
    pose_difference,
    truth_figures,
)
from palmcast.calibration.intrinsics import intrinsics_error


def test_intrinsics_within_one_percent(calibration, rig):
    err = intrinsics_error(calibration.K, rig.K)
    assert max(err.values()) < 0.01, err
    assert calibration.figures["intrinsics_rms_px"] < 0.5


def test_camera_pose_within_5mm_and_half_degree(calibration, rig):
    position, rotation = pose_difference(calibration.T_base_cam, rig.T_base_cam)
    assert position < 0.005
    assert rotation < 0.5


def test_all_figures_pass_the_default_gate(calibration, rig):
    figures = calibration.figures | truth_figures(calibration, rig.K, rig.T_base_cam)
    assert {"table_offset_m", "table_tilt_deg", "cross_check_position_m"} <= set(figures)
    result = evaluate(figures, Thresholds())
    assert result.passed, result.failures
    assert abs(figures["table_offset_m"]) < 0.003
    assert figures["cross_check_position_m"] < 0.001


def test_colmap_cross_check_rejects_outliers(capture, calibration, board):
    """Three corners moved by 15 px: pycolmap's RANSAC drops them and still finds the pose."""
    from palmcast.calibration import BoardDetector

    view = capture.known[0]
    det = BoardDetector(board).require(view.image, view.name)
    pixels = det.image_points.copy()
    pixels[:3] += 15.0
    bad = BoardObservation(det._replace(image_points=pixels), view.T_base_board)
    T_colmap, inliers = colmap_camera_to_base([bad], calibration.K, calibration.dist,
                                              capture.image_size)
    assert inliers == len(pixels) - 3
    T_true = calibration.T_base_cam
    assert pose_difference(T_colmap, T_true)[0] < 0.005
    # plain PnP has no outlier rejection and is pulled away by the same corners
    T_pnp = estimate_camera_to_base([bad], calibration.K, calibration.dist).T_base_cam
    assert pose_difference(T_pnp, T_true)[0] > pose_difference(T_colmap, T_true)[0]


def test_calibration_is_deterministic(capture, board, calibration):
    from palmcast.calibration import calibrate

    again = calibrate(capture, board)
    assert np.array_equal(again.K, calibration.K)
    assert np.array_equal(again.T_base_cam, calibration.T_base_cam)
    assert again.figures == calibration.figures
