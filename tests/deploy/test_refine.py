"""Grasp refinement from the depth image: the contact moves to the nearest proud pixel, or not at all."""

import numpy as np
import pytest

from palmcast.config import build
from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.execute import ExecuteParams
from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.deploy.refine import RefineParams, refine_contact

W, H = 160, 120


def _calib():
    K = np.array([[150.0, 0, W / 2], [0, 150.0, H / 2], [0, 0, 1]])
    return CameraCalibration(K, (W, H), np.eye(4))


def _wall(bump=None, height=0.03):
    """A fronto-parallel wall 1 m away; ``bump`` (u0, u1, v0, v1) pixels stand ``height`` m proud."""
    depth = np.full((H, W), 1.0, np.float32)
    if bump is not None:
        u0, u1, v0, v1 = bump
        depth[v0:v1, u0:u1] = 1.0 - height
    return depth


def _h(x, y):
    h = np.zeros((7, 8))
    h[:, 0], h[:, 1], h[:, 2] = x + np.linspace(0, 0.1, 7), y, 0.1
    return h


def test_the_contact_row_lands_on_the_nearest_proud_pixel_and_the_path_keeps_its_shape():
    depth = _wall((94, 104, 58, 62))  # a handle 0.05 right of the forecast's contact (row 3: u = 85)
    h = _h(0.5, 0.5)
    out, shift = refine_contact(h, depth, _calib(), RefineParams(enabled=True, row=3))
    u, v = out[2, 0] * W, out[2, 1] * H
    assert 94 <= u <= 104 and 58 <= v <= 62
    assert shift is not None and shift[0] > 0
    np.testing.assert_allclose(out[:, :2] - h[:, :2], np.broadcast_to(shift, (7, 2)))  # one shift for all rows
    np.testing.assert_array_equal(out[:, 2:], h[:, 2:])


@pytest.mark.parametrize("depth", [_wall(), _wall((94, 104, 58, 62), height=0.2), _wall((150, 158, 10, 14))],
                         ids=["flat", "too-proud", "too-far"])
def test_no_candidate_leaves_the_forecast_as_it_is(depth):
    h = _h(0.5, 0.5)
    out, shift = refine_contact(h, depth, _calib(), RefineParams(enabled=True))
    assert shift is None
    np.testing.assert_array_equal(out, h)


def test_off_by_default_and_checked():
    h = _h(0.5, 0.5)
    out, shift = refine_contact(h, _wall((94, 104, 58, 62)), _calib(), ExecuteParams().refine)
    assert shift is None and np.array_equal(out, h)
    with pytest.raises(DeployInputError, match=r"trials.execute.refine.radius"):
        build(ExecuteParams, {"refine": {"radius": 0.5}}, "trials.execute", DeployInputError)
    with pytest.raises(DeployInputError, match=r"trials.execute.refine: unknown parameter"):
        build(ExecuteParams, {"refine": {"radios": 0.5}}, "trials.execute", DeployInputError)
    with pytest.raises(DeployInputError, match=r"refine.row: 9 is beyond"):
        refine_contact(h, _wall(), _calib(), RefineParams(enabled=True, row=9))
