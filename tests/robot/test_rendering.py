"""The one-pass RGB-D render equals MuJoCo's two-pass one, bit for bit (palmcast.world.rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.world import rendering
from palmcast.world.robot import RobotScene, SceneParams

# one task per object kind, and Table 3's preset
CASES = [("open_top_drawer", "task"), ("close_door", "task"), ("open_toaster", "task"), ("move_bowl", "task"),
         ("move_veggies", "task"), ("close_bottom_drawer", "drawers_half")]


@pytest.mark.parametrize(("task", "preset"), CASES)
def test_one_pass_rgbd_equals_two_pass(task: str, preset: str) -> None:
    scene = RobotScene.make(task, 7, SceneParams(randomize_camera=False), preset=preset)
    r = scene.renderer()
    rng = np.random.default_rng(0)
    for k in range(3):  # at home, then the arm driven to random joint targets (it moves through the view)
        if k:
            scene.data.ctrl[scene.actuator_ids[:7]] += rng.normal(0.0, 0.4, 7)
            scene.step(60)
        rgb, depth = scene.render_rgbd()
        ref_rgb, ref_depth = rendering.render_rgbd_two_pass(r, scene.data, "robot_camera")
        np.testing.assert_array_equal(rgb, ref_rgb)
        np.testing.assert_array_equal(depth, ref_depth)
        assert depth.dtype == np.float32 and rgb.dtype == np.uint8
    # the goal render (robot stowed, object in its goal state) goes through the same read
    goal_rgb, goal_depth = scene.render_goal_rgbd()
    scene.set_goal_state()
    ref_rgb, ref_depth = rendering.render_rgbd_two_pass(r, scene.data, "robot_camera")
    np.testing.assert_array_equal(goal_rgb, ref_rgb)
    np.testing.assert_array_equal(goal_depth, ref_depth)


def test_one_pass_rgb_equals_render_rgb() -> None:
    scene = RobotScene.make("open_door", 3, SceneParams(randomize_camera=False))
    rgb, _ = scene.render_rgbd()
    np.testing.assert_array_equal(rgb, scene.render_rgb())


def test_scenes_of_two_kinds_interleaved() -> None:
    """Each kind has its own GL context: reading one kind's pixels after another's must not mix them."""
    a = RobotScene.make("open_door", 1, SceneParams(randomize_camera=False))
    b = RobotScene.make("move_bowl", 1, SceneParams(randomize_camera=False))
    a_rgb, a_depth = a.render_rgbd()
    b_rgb, _ = b.render_rgbd()
    a2_rgb, a2_depth = a.render_rgbd()
    np.testing.assert_array_equal(a_rgb, a2_rgb)
    np.testing.assert_array_equal(a_depth, a2_depth)
    ref = rendering.render_rgbd_two_pass(b.renderer(), b.data, "robot_camera")
    np.testing.assert_array_equal(b_rgb, ref[0])


def test_small_font_atlas_changes_no_pixel() -> None:
    """make_renderer's 50% font (overlay text only) against MuJoCo's default 150% one."""
    import mujoco

    scene = RobotScene.make("open_top_drawer", 2, SceneParams(randomize_camera=False))
    default = mujoco.Renderer(scene.model, scene.params.height, scene.params.width)
    try:
        ref = rendering.render_rgbd_two_pass(default, scene.data, "robot_camera")
    finally:
        default.close()
    rgb, depth = scene.render_rgbd()
    np.testing.assert_array_equal(rgb, ref[0])
    np.testing.assert_array_equal(depth, ref[1])
