"""The robot scene: deterministic layouts, a camera model that matches the renderer, the spec hook."""


import mujoco
import numpy as np
import pytest

from palmcast.world import robot_camera as rc  # noqa: E402
from palmcast.world.robot import (  # noqa: E402
    TASKS,
    RobotScene,
    RobotWorldError,
    SceneParams,
    build_scene_spec,
    sample_layout,
)

SMALL = SceneParams(width=160, height=120)


def test_layout_is_deterministic_and_in_range() -> None:
    for task in TASKS:
        a, b = sample_layout(task, 7), sample_layout(task, 7)
        assert a == b
        c = a.camera
        r = c.rotation()
        assert rc.pose_in_range(np.array(c.position), r[:, 2])
    assert sample_layout("open_door", 1) != sample_layout("open_door", 2)


def test_initial_states_follow_the_task() -> None:
    for seed in range(5):
        op = sample_layout("open_top_drawer", seed)
        cl = sample_layout("close_top_drawer", seed)
        travel = op.object_params.travel
        assert op.initial_state["top"] <= 0.05 * travel
        assert cl.initial_state["top"] >= 0.5 * travel
    half = sample_layout("open_bottom_drawer", 0, preset="drawers_half")
    assert half.initial_state == {"top": 0.0, "bottom": 0.5 * half.object_params.travel}


def test_bad_task_and_preset() -> None:
    with pytest.raises(RobotWorldError, match="unknown task 'fly'"):
        sample_layout("fly", 0)
    with pytest.raises(RobotWorldError, match="drawers_half"):
        sample_layout("open_door", 0, preset="drawers_half")


def test_render_and_camera_model_agree() -> None:
    scene = RobotScene.make("open_top_drawer", 3, SMALL)
    rgb, depth = scene.render_rgbd()
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    k, t = scene.camera_intrinsics(), scene.camera_to_base()
    # project the top handle's site: the depth there is the handle's (nearest) camera depth
    sid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, scene.info.sites["top_handle"])
    p = scene.data.site_xpos[sid]
    pc = t[:3, :3].T @ (p - t[:3, 3])
    u, v = (k @ pc)[:2] / pc[2]
    patch = depth[int(round(v)) - 1 : int(round(v)) + 2, int(round(u)) - 1 : int(round(u)) + 2]
    assert abs(patch.min() - pc[2]) < 0.02
    # a table pixel near the bottom edge back-projects onto the table plane z = 0
    u, v = 80, 115
    ray = np.linalg.inv(k) @ np.array([u, v, 1.0])
    point = t[:3, :3] @ (ray * depth[v, u]) + t[:3, 3]
    assert abs(point[2]) < 0.005
    scene.render_goal_rgbd()  # restores the state
    assert scene.object_state().joints == pytest.approx(scene.layout.initial_state, abs=1e-9)


def test_spec_hook_adds_a_body() -> None:
    layout = sample_layout("open_door", 0, SMALL)
    spec, info = build_scene_spec("door", SMALL)
    board = spec.worldbody.add_body(name="board", pos=[0.5, -0.3, 0.3], mocap=True)
    board.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.07, 0.002], contype=0, conaffinity=0
    )
    scene = RobotScene.from_spec(spec, info, layout, SMALL)
    assert mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, "board") >= 0
    rgb, _ = scene.render_rgbd()
    assert rgb.std() > 0


def test_newer_scene_supersedes_older() -> None:
    a = RobotScene.make("move_bowl", 0, SMALL)
    RobotScene.make("move_bowl", 1, SMALL)
    with pytest.raises(RobotWorldError, match="superseded"):
        a.render_rgbd()
    own = RobotScene.make("move_bowl", 2, SMALL, shared=False)
    RobotScene.make("move_bowl", 3, SMALL)
    own.step(1)


def test_spatula_held_by_friction() -> None:
    scene = RobotScene.make("move_veggies", 0, SMALL)
    p0, _ = scene.tcp_pose()
    sid = scene.spatula_body_id
    start = scene.data.xpos[sid].copy()
    scene.step(250)  # one second
    assert np.linalg.norm(scene.data.xpos[sid] - start) < 0.01
    assert scene.model.neq == 0  # no welds


@pytest.mark.parametrize("task", ["move_bowl", "move_veggies", "open_door"])
def test_goal_render_moves_the_object_and_restores(task: str) -> None:
    scene = RobotScene.make(task, 1, SMALL)
    before = scene.object_state().as_vector()
    rgb0, _ = scene.render_rgbd()
    scene.set_goal_state()
    goal = scene.object_state().as_vector()
    assert np.abs(goal - before).max() > 0.05
    scene.reset()
    rgb1, _ = scene.render_goal_rgbd()
    np.testing.assert_array_equal(scene.object_state().as_vector(), before)
    assert np.abs(rgb1.astype(int) - rgb0.astype(int)).mean() > 1.0
