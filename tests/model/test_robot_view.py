"""Forecasts scored in the robot's view: contact errors, the constant, and the localisation gate."""

import csv

import numpy as np
import pytest

from palmcast.forecast import robot_view as rv
from palmcast.geometry import exp_so3, log_so3


def _views(n, rng, tokens=None):
    xy = rng.uniform(0.2, 0.8, size=(n, 2))
    rot = log_so3(exp_so3(rng.normal(0, 0.5, size=(n, 3))))
    first = tokens if tokens is not None else rng.normal(size=(n, 4, 3))
    return rv.RobotViews(first, None, xy, rot)


def test_contact_scores_measure_the_contact_row_only():
    rng = np.random.default_rng(0)
    v = _views(5, rng)
    s = np.zeros((5, 2, 7, 8))
    s[:, :, 2, :2] = v.contact_xy[:, None]  # exact contact at row 3
    s[:, 1, 2, 0] += 0.1  # the second sample 0.1 off in x
    s[:, :, 2, 5:8] = v.contact_rot[:, None]
    s[:, :, 0, :2] = 5.0  # other rows do not count
    got = rv.contact_scores(s, v, 2)
    assert got["contact_error"] == pytest.approx(0.05)
    assert got["contact_error_best"] == pytest.approx(0.0)
    assert got["rotation_error_deg"] == pytest.approx(0.0, abs=1e-6)
    assert got["views"] == 5


def test_load_views_reads_one_table(tmp_path):
    import cv2

    (tmp_path / "images").mkdir()
    rows = []
    for i, table in enumerate(("table1", "table2", "table1")):
        cv2.imwrite(str(tmp_path / "images" / f"{i}.png"), np.full((24, 32, 3), 40 * i, np.uint8))
        rows.append([i, table, "door", "open_door", 7, 0.5, 0.25, 0, 0, 0.1, f"images/{i}.png", ""])
    with (tmp_path / "views.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("view", "table", "cell", "task", "seed", "contact_x", "contact_y", "contact_rx", "contact_ry",
                    "contact_rz", "image", "goal_image"))
        w.writerows(rows)

    class Encoder:  # what encode_images needs of a backbone
        pass

    calls = []
    rv_encode = rv.encode_images
    try:
        rv.encode_images = lambda bb, imgs: calls.append(len(imgs)) or np.zeros((len(imgs), 2, 3), np.float16)
        got = rv.load_views(tmp_path, "table1", Encoder(), with_goal=False)
        assert rv.load_views(tmp_path, "table3", Encoder(), with_goal=False) is None
    finally:
        rv.encode_images = rv_encode
    assert got.first.shape == (2, 2, 3) and calls == [2]
    np.testing.assert_allclose(got.contact_xy, [[0.5, 0.25], [0.5, 0.25]])
    with pytest.raises(rv.ev.EvaluationError, match="views.csv: cannot read"):
        rv.load_views(tmp_path / "missing", "table1", Encoder(), with_goal=False)
