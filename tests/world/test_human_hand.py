"""The Adroit hand: posing the palm frame, the OpenPose mapping, the mirrored left hand."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from palmcast.world import human_hand as hh


@pytest.fixture(scope="module", params=["right", "left"])
def posed(request: pytest.FixtureRequest):
    spec, info = hh.hand_spec(request.param)
    model = spec.compile()
    return request.param, model, mujoco.MjData(model), hh.HandPoser(model, info)


def test_palm_frame_goes_where_it_is_put(posed) -> None:
    side, model, data, poser = posed
    rng = np.random.default_rng(0)
    for _ in range(5):
        f, n = rng.normal(size=3), rng.normal(size=3)
        r = hh.hand_rotation(f, n, side)
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) == pytest.approx(1.0)
        p = rng.uniform(-0.5, 0.5, 3)
        poser.set_pose(data, p, r, hh.blend_grips("open", "hook", rng.random()))
        mujoco.mj_kinematics(model, data)
        centre, rot = poser.palm_frame(data)
        assert np.allclose(centre, p, atol=1e-9)
        assert np.allclose(rot, r, atol=1e-9)


def test_openpose_layout_matches_the_hand_frame(posed) -> None:
    """Fingers extend along −x (right) / +x (left) of the canonical frame, the thumb on +y."""
    side, model, data, poser = posed
    poser.set_pose(data, np.zeros(3), np.eye(3), hh.GRIPS["flat"])
    mujoco.mj_kinematics(model, data)
    j = poser.joints21(data)
    assert j.shape == (21, 3) and len(hh.OPENPOSE_JOINTS) == 21
    finger = j[12] - j[0]  # middle tip minus wrist
    sign = -1.0 if side == "right" else 1.0
    assert sign * finger[0] > 0.12
    assert (j[4] - j[17])[1] > 0.03  # thumb tip on the thumb side of the little MCP
    # finger chains run outwards from the wrist
    for base in (5, 9, 13, 17):
        d = [np.linalg.norm(j[base + k] - j[0]) for k in range(4)]
        assert d == sorted(d)


def test_left_hand_is_the_mirror_of_the_right() -> None:
    out = {}
    for side in ("right", "left"):
        spec, info = hh.hand_spec(side)
        model = spec.compile()
        data = mujoco.MjData(model)
        poser = hh.HandPoser(model, info)
        poser.set_pose(data, np.zeros(3), np.eye(3), hh.GRIPS["hook"])
        mujoco.mj_kinematics(model, data)
        out[side] = poser.joints21(data)
    assert np.allclose(out["left"], out["right"] @ hh.MIRROR, atol=1e-6)


def test_hand_geoms_are_in_the_hand_group_and_never_collide() -> None:
    spec, _ = hh.hand_spec("right")
    model = spec.compile()
    visible = [g for g in range(model.ngeom) if model.geom_group[g] == hh.HAND_GEOM_GROUP]
    assert len(visible) > 15
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()


def test_errors() -> None:
    with pytest.raises(hh.HandError, match="valid: right, left"):
        hh.hand_spec("middle")
    with pytest.raises(hh.HandError, match="unknown grip"):
        hh.blend_grips("fist", "open", 0.5)
    with pytest.raises(hh.HandError, match="parallel"):
        hh.hand_rotation(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), "right")
