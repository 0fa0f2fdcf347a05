"""The object library: names, ranges, state reading, stability, errors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from palmcast.world import objects as ob


def _scene(kind: str, state: dict[str, float] | None = None, params=None, yaw: float = 0.3):
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    info = ob.build_object(spec, kind, kind, ob.Placement(0.1, -0.2, 0.0, yaw), params, state)
    model = spec.compile()
    data = mujoco.MjData(model)
    ob.apply_state(model, data, info, info.initial_state)
    mujoco.mj_forward(model, data)
    return model, data, info


@pytest.mark.parametrize("kind", ob.OBJECT_KINDS)
def test_every_kind_builds_with_named_elements(kind: str) -> None:
    model, data, info = _scene(kind)
    for name in list(info.joints.values()):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0
    for name in list(info.bodies.values()):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0
    for role, name in info.sites.items():
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name) >= 0
        pos, rot = ob.site_frame(model, data, info, role)
        assert pos.shape == (3,) and np.allclose(rot @ rot.T, np.eye(3), atol=1e-6)
    assert all(n.startswith(f"{kind}/") for n in info.geoms)


@pytest.mark.parametrize(
    ("kind", "state"),
    [
        ("drawers", {"top": 0.12, "bottom": 0.05}),
        ("door", {"hinge": 1.1}),
        ("toaster", {"hinge": 0.9}),
    ],
)
def test_articulations_hold_their_state_under_physics(kind: str, state: dict[str, float]) -> None:
    model, data, info = _scene(kind, state)
    assert ob.read_state(model, data, info).joints == pytest.approx(state)
    for _ in range(500):  # 1 s
        mujoco.mj_step(model, data)
    after = ob.read_state(model, data, info).joints
    for role, value in state.items():
        assert after[role] == pytest.approx(value, abs=0.02), (role, after)


def test_ranges_are_radians_and_closed_at_zero() -> None:
    _, _, door = _scene("door")
    _, _, toaster = _scene("toaster")
    _, _, drawers = _scene("drawers")
    assert door.joint_ranges["hinge"] == (0.0, ob.DoorParams().max_angle)
    assert toaster.joint_ranges["hinge"] == (0.0, ob.ToasterParams().max_angle)
    assert drawers.joint_ranges == {"bottom": (0.0, 0.24), "top": (0.0, 0.24)}


@pytest.mark.parametrize("hinge_side", ["left", "right"])
def test_opening_moves_handles_towards_the_front(hinge_side: str) -> None:
    """Positive joint values open outwards: the handle moves along the object's front (−y local)."""
    yaw = 0.3
    front = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    for kind, role, site, value in [
        ("drawers", "top", "top_handle", 0.15),
        ("door", "hinge", "handle", 1.0),
        ("toaster", "hinge", "handle", 1.0),
    ]:
        params = ob.DoorParams(hinge_side=hinge_side) if kind == "door" else None
        m, d, info = _scene(kind, None, params, yaw)
        p0, r0 = ob.site_frame(m, d, info, site)
        assert np.dot(r0[:, 2], front) > 0.99  # site z is the outward normal
        ob.apply_state(m, d, info, {role: value})
        mujoco.mj_forward(m, d)
        p1, _ = ob.site_frame(m, d, info, site)
        assert np.dot(p1 - p0, front) > 0.05, (kind, hinge_side)


def test_joint_axis_world_matches_the_table() -> None:
    m, d, info = _scene("drawers", yaw=0.0)
    _, axis = ob.joint_axis_world(m, d, info, "top")
    assert np.allclose(axis, [0.0, -1.0, 0.0], atol=1e-9)
    m, d, info = _scene("door", yaw=0.0)
    anchor, axis = ob.joint_axis_world(m, d, info, "hinge")
    assert np.allclose(np.abs(axis), [0.0, 0.0, 1.0], atol=1e-9)


def test_free_bodies_rest_upright() -> None:
    for kind in ("bowl", "veggies"):
        model, data, info = _scene(kind)
        for _ in range(500):
            mujoco.mj_step(model, data)
        st = ob.read_state(model, data, info)
        assert set(st.poses) == set(info.free_bodies)
        for role, pose in st.poses.items():
            assert pose.shape == (7,)
            assert ob.tilt_angle(pose) < 0.1, (role, pose)
    model, data, info = _scene("veggies")
    assert len(info.free_bodies) == ob.VeggiesParams().n_pieces


def test_tilt_angle_of_a_quarter_turn() -> None:
    q = np.array([0, 0, 0, np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])
    assert ob.tilt_angle(q) == pytest.approx(np.pi / 2)


def test_two_instances_coexist() -> None:
    spec = mujoco.MjSpec()
    a = ob.build_object(spec, "drawers", "left", ob.Placement(-0.4, 0, 0, 0))
    b = ob.build_object(spec, "drawers", "right", ob.Placement(0.4, 0, 0, 0), state={"top": 0.2})
    model = spec.compile()
    data = mujoco.MjData(model)
    ob.apply_state(model, data, b, b.initial_state)
    assert ob.read_state(model, data, a).joints["top"] == 0.0
    assert ob.read_state(model, data, b).joints["top"] == pytest.approx(0.2)


def test_errors_name_the_problem_and_valid_choices() -> None:
    spec = mujoco.MjSpec()
    with pytest.raises(ob.ObjectError, match="valid: drawers, door, toaster, bowl, veggies"):
        ob.build_object(spec, "fridge", "f", ob.Placement())
    with pytest.raises(ob.ObjectError, match="outside its range"):
        ob.build_object(spec, "door", "d", ob.Placement(), state={"hinge": 3.0})
    with pytest.raises(ob.ObjectError, match="no articulation 'lid'"):
        ob.build_object(spec, "toaster", "t", ob.Placement(), state={"lid": 0.1})
    with pytest.raises(ob.ObjectError, match="Handle.shape: 'hook' is not one of bar, knob"):
        ob.DrawersParams(handle=ob.Handle(shape="hook"))  # type: ignore[arg-type]
    with pytest.raises(ob.ObjectError, match="Handle.length=0.0 must be > 0"):
        ob.Handle(length=0.0)
    with pytest.raises(ob.ObjectError, match="needs DoorParams"):
        ob.build_object(spec, "door", "d2", ob.Placement(), ob.BowlParams())
    assert issubclass(ob.ObjectError, ob.WorldError)
