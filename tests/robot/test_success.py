"""Success criteria and failure modes on hand-made object states."""

import mujoco
import numpy as np
import pytest

from palmcast.world import objects as obj
from palmcast.world import success as s


def _info(kind: str) -> obj.ObjectInfo:
    spec = mujoco.MjSpec()
    return obj.build_object(spec, kind, kind, obj.Placement())


def _joints(info: obj.ObjectInfo, **values: float) -> obj.ObjectState:
    return obj.ObjectState(info.kind, info.name, dict(values), {})


def _poses(info: obj.ObjectInfo, **xy: tuple[float, float, float]) -> obj.ObjectState:
    poses = {}
    for k, (x, y, tilt) in xy.items():
        poses[k] = np.array([x, y, 0.0, np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])
    return obj.ObjectState(info.kind, info.name, {}, poses)


def test_drawer_open_close_and_outcomes() -> None:
    info = _info("drawers")
    t = info.joint_ranges["top"][1]
    closed = _joints(info, top=0.0, bottom=0.0)
    opened = _joints(info, top=0.6 * t, bottom=0.0)
    assert s.task_success("open_top_drawer", info, closed, opened)
    assert not s.task_success("open_bottom_drawer", info, closed, opened)
    assert s.task_success("close_top_drawer", info, opened, closed)
    assert s.outcomes(info, closed, opened) == ("open_top_drawer",)
    small = _joints(info, top=0.3 * t, bottom=0.0)  # below open_min
    assert not s.task_success("open_top_drawer", info, closed, small)
    assert (
        s.classify_failure("open_bottom_drawer", info, closed, opened, True, False) == "wrong_goal"
    )
    assert s.classify_failure("open_top_drawer", info, closed, small, True, False) == "stuck"
    assert s.classify_failure("open_top_drawer", info, closed, closed, False, False) == "no_contact"
    assert s.classify_failure("open_top_drawer", info, closed, opened, True, True) == ""


def test_door_wrong_way_is_wrong_goal() -> None:
    info = _info("door")
    m = info.joint_ranges["hinge"][1]
    half, more = _joints(info, hinge=0.5 * m), _joints(info, hinge=0.9 * m)
    assert s.task_success("open_door", info, half, more)
    assert s.classify_failure("close_door", info, half, more, True, False) == "wrong_goal"


def test_bowl_moved_without_toppling() -> None:
    info = _info("bowl")
    a = _poses(info, bowl=(0.5, 0.0, 0.0))
    moved = _poses(info, bowl=(0.5, 0.08, 0.1))
    toppled = _poses(info, bowl=(0.5, 0.08, 1.2))
    assert s.task_success("move_bowl", info, a, moved)
    assert not s.task_success("move_bowl", info, a, toppled)
    assert s.goal_reached("move_bowl", info, a, moved, (0.0, 0.1))
    assert not s.goal_reached("move_bowl", info, a, moved, (0.0, -0.1))
    # moved the other way from the goal: a plausible change, but not the goal's
    assert s.classify_failure("move_bowl", info, a, moved, True, False) == "wrong_goal"
    assert s.classify_failure("move_bowl", info, a, toppled, True, False) == "stuck"


def test_veggies_half_the_pieces() -> None:
    info = _info("veggies")
    names = [f"piece{i}" for i in range(4)]
    a = _poses(info, **{n: (0.1 * i, 0.0, 0.0) for i, n in enumerate(names)})
    two = _poses(info, **{n: (0.1 * i, 0.05 if i < 2 else 0.0, 0.0) for i, n in enumerate(names)})
    one = _poses(info, **{n: (0.1 * i, 0.05 if i < 1 else 0.0, 0.0) for i, n in enumerate(names)})
    assert s.task_success("move_veggies", info, a, two)
    assert not s.task_success("move_veggies", info, a, one)
    assert s.classify_failure("move_veggies", info, a, two, True, False) == "wrong_goal"
    assert s.classify_failure("move_veggies", info, a, one, True, False) == "stuck"


def test_errors_and_table() -> None:
    info = _info("door")
    st = _joints(info, hinge=0.0)
    with pytest.raises(s.SuccessError, match="not defined on a door"):
        s.task_success("move_bowl", info, st, st)
    with pytest.raises(s.SuccessError, match="closed_max"):
        s.Thresholds(closed_max=0.5, open_min=0.4)
    assert "open_min" in s.thresholds_table()
    assert s.state_scalars(info, st) == {"hinge": 0.0}
