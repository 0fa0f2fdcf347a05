"""Property tests for SO(3) maps and the ⊖/⊕ palm-pose operators."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from palmcast.geometry import (
    GeometryError,
    angle_deg,
    compose,
    delta,
    exp_so3,
    from_deltas,
    log_so3,
    project_to_so3,
    to_deltas,
)

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
rotvecs = arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0))


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    xy = draw(arrays(np.float64, (2,), elements=st.floats(-1.0, 2.0)))
    s = draw(st.floats(0.01, 5.0))
    t = draw(arrays(np.float64, (2,), elements=finite))
    w = draw(rotvecs)
    return np.concatenate([xy, [s], t, w])


@settings(max_examples=60, deadline=None)
@given(rotvecs)
def test_exp_log_roundtrip_matrix(w: np.ndarray) -> None:
    r = exp_so3(w)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(exp_so3(log_so3(r)), r, atol=1e-9)
    assert np.linalg.norm(log_so3(r)) <= np.pi + 1e-9


@settings(max_examples=60, deadline=None)
@given(poses(), poses())
def test_compose_undoes_delta(h0: np.ndarray, h1: np.ndarray) -> None:
    a = delta(h0, h1)
    back = compose(h0, a)
    assert np.allclose(back[:5], h1[:5], atol=1e-9)
    assert angle_deg(exp_so3(back[5:]), exp_so3(h1[5:])) < 1e-6


@settings(max_examples=40, deadline=None)
@given(poses(), poses(), poses())
def test_rotations_compose_not_subtract(h0: np.ndarray, h1: np.ndarray, h2: np.ndarray) -> None:
    """R_0 exp(a_1) exp(a_2) = R_2: deltas chain as group products."""
    a1, a2 = delta(h0, h1), delta(h1, h2)
    r = exp_so3(h0[5:]) @ exp_so3(a1[5:]) @ exp_so3(a2[5:])
    assert angle_deg(r, exp_so3(h2[5:])) < 1e-6
    assert np.isclose(a1[2] + a2[2], np.log(h2[2] / h0[2]))


def test_rotation_delta_is_relative_rotation_not_difference() -> None:
    h0 = np.array([0.5, 0.5, 1.0, 0, 0, 0, 0, np.pi / 2])
    h1 = np.array([0.5, 0.5, 1.0, 0, 0, np.pi / 2, 0, np.pi / 2])
    a = delta(h0, h1)
    expected = log_so3(exp_so3(h0[5:]).T @ exp_so3(h1[5:]))
    assert np.allclose(a[5:], expected)
    assert not np.allclose(a[5:], h1[5:] - h0[5:])  # the naive difference is wrong here


@settings(max_examples=30, deadline=None)
@given(st.lists(poses(), min_size=2, max_size=7))
def test_trajectory_roundtrip(traj_list: list[np.ndarray]) -> None:
    traj = np.stack(traj_list)  # (T, 8)
    h1, a = to_deltas(traj)
    assert a.shape == (len(traj_list) - 1, 8)
    assert np.array_equal(h1, traj[0])  # h_1 is absolute, not zero
    back = from_deltas(h1, a)
    assert np.allclose(back[:, :5], traj[:, :5], atol=1e-8)
    assert np.all(angle_deg(exp_so3(back[:, 5:]), exp_so3(traj[:, 5:])) < 1e-5)


def test_batched_shapes() -> None:
    rng = np.random.default_rng(0)
    traj = rng.normal(size=(4, 7, 8))
    traj[..., 2] = rng.uniform(0.1, 2, size=(4, 7))
    h1, a = to_deltas(traj)
    assert h1.shape == (4, 8) and a.shape == (4, 6, 8)
    assert from_deltas(h1, a).shape == (4, 7, 8)


def test_project_to_so3_fixes_noise() -> None:
    r = exp_so3(np.array([0.3, -1.0, 0.2]))
    noisy = r + 1e-3 * np.random.default_rng(1).normal(size=(3, 3))
    p = project_to_so3(noisy)
    assert np.allclose(p @ p.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(p), 1)
    assert angle_deg(p, r) < 0.2


def test_bad_inputs_raise_one_clear_error() -> None:
    with pytest.raises(GeometryError, match="trailing dimension 8"):
        delta(np.zeros(7), np.zeros(7))
    with pytest.raises(GeometryError, match="positive"):
        delta(np.zeros(8), np.ones(8))
    with pytest.raises(GeometryError, match="NaN"):
        exp_so3(np.array([np.nan, 0, 0]))
