"""Forecast figures: samples and labels land where their normalised coordinates say, byte-stably."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from palmcast.forecast.figures import LABEL, SAMPLE, draw_forecast


def near(pixel: np.ndarray, colour: tuple[int, int, int], tol: int = 25) -> bool:
    """Anti-aliased lines blend at their edges: close enough to the drawn colour."""
    return bool(np.all(np.abs(pixel.astype(int) - colour) <= tol))


def _traj(x0: float, y0: float, dx: float, dy: float, t: int = 7) -> np.ndarray:
    h = np.zeros((t, 8), np.float32)
    h[:, 0] = x0 + dx * np.arange(t)
    h[:, 1] = y0 + dy * np.arange(t)
    return h


def test_paths_are_drawn_at_their_pixels_and_bytes_are_stable(tmp_path: Path) -> None:
    frame = np.full((120, 200, 3), 128, np.uint8)
    truth = _traj(0.2, 0.5, 0.05, 0.0)  # horizontal, row 60, from x = 40 px
    samples = np.stack([_traj(0.5, 0.2, 0.0, 0.1)])  # vertical, column 100, from y = 24 px
    valid = np.ones(7, bool)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    draw_forecast(frame, samples, truth, valid, a)
    draw_forecast(frame, samples, truth, valid, b)
    assert a.read_bytes() == b.read_bytes()
    img = cv2.imread(str(a))
    assert near(img[60, 70], LABEL)  # on the labelled path
    assert near(img[50, 100], SAMPLE)  # on the sample's path
    assert tuple(img[100, 20]) == (128, 128, 128)  # away from both


def test_invalid_steps_are_not_drawn(tmp_path: Path) -> None:
    frame = np.full((120, 200, 3), 128, np.uint8)
    truth = _traj(0.2, 0.5, 0.05, 0.0)
    valid = np.array([True, True, False, False, False, False, False])
    path = tmp_path / "f.png"
    draw_forecast(frame, np.zeros((0, 7, 8)), truth, valid, path)
    img = cv2.imread(str(path))
    assert near(img[60, 45], LABEL)  # first segment, valid
    assert tuple(img[60, 90]) == (128, 128, 128)  # beyond the last valid step
