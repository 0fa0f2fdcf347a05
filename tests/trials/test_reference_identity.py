"""The cheaper trials give the reference code path's trials, bit for bit (palmcast.trials.reference).

Each trial runs twice in one process, once the current way and once inside
``reference_path()`` (two-pass RGB-D renders, ``mink.solve_ik``, one Slerp call per
sub-target), and must give the same row, the same observation and the same TCP path at
every control step (stronger than the CSV's rounding). Cells: open drawer, door, bowl,
veggies (the spatula) and Table 3's two-drawer scene; policies: the oracle (reaches),
random (an unreachable forecast's 80-iteration IK), scene flow (goal renders); the recorded
trial (a GIF clip) too.
"""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.deploy.ik import PandaIK
from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.trials.design import SUITES, TrialSpec, trial_seed
from palmcast.trials.policies import OraclePolicy, RandomPolicy, SceneFlowPolicy
from palmcast.trials.reference import reference_path
from palmcast.trials.runner import TrialsConfig, run_trial
from palmcast.world.robot import RobotScene, SceneParams


def _cell(key: str):
    table, name = key.split("/")
    suite = {"table1": "table1", "table2": "table2", "table3": "table3_goal"}[table]
    return next(c for c in SUITES[suite] if c.name == name)


def _spec(key: str, index: int) -> TrialSpec:
    cell = _cell(key)
    return TrialSpec(cell, index, cell.tasks[index % len(cell.tasks)], trial_seed(0, cell, index))


def _pool() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    n, t = 40, 7
    traj = np.zeros((n, t, 8))
    traj[:, :, 0] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 1] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 2] = 0.3
    traj[:, :, 5:8] = rng.normal(0, 0.3, (n, 1, 3))
    return traj, np.ones((n, t), bool)


@pytest.fixture(scope="module")
def calib() -> CameraCalibration:
    scene = RobotScene.make("open_door", 0, SceneParams(randomize_camera=False))
    return CameraCalibration(scene.camera_intrinsics(), scene.image_size, scene.camera_to_base())


CASES = [
    ("oracle", "table2/open_drawer", 1),
    ("oracle", "table1/door", 0),  # index 0: the recorded trial (clips=1)
    ("oracle", "table2/move_bowl", 2),
    ("oracle", "table1/veggies", 3),
    ("oracle", "table3/bottom_close", 1),
    ("random", "table1/drawer", 1),
    ("random", "table2/open_door", 2),
    ("random", "table1/veggies", 1),
    ("scene_flow", "table2/close_drawer", 1),
    ("scene_flow", "table3/top_open", 2),
]


@pytest.mark.parametrize(("method", "key", "index"), CASES)
def test_trial_equals_reference_path(method: str, key: str, index: int, calib: CameraCalibration) -> None:
    cfg = TrialsConfig(trials_per_cell=4, table3_trials=4, clips=1)
    policy = {"oracle": OraclePolicy, "scene_flow": SceneFlowPolicy,
              "random": lambda: RandomPolicy(*_pool(), cfg.table_xy)}[method]()
    spec = _spec(key, index)
    new = run_trial(method, spec, policy, calib, cfg, PandaIK(cfg.execute.ik))
    with reference_path():
        ref = run_trial(method, spec, policy, calib, cfg, PandaIK(cfg.execute.ik, reference=True))
    assert new.result.row() == ref.result.row()
    np.testing.assert_array_equal(new.observation.rgb, ref.observation.rgb)
    np.testing.assert_array_equal(new.observation.depth, ref.observation.depth)
    if spec.uses_goal:
        np.testing.assert_array_equal(new.observation.goal_depth, ref.observation.goal_depth)
    np.testing.assert_array_equal(new.trajectory, ref.trajectory)
    assert (new.execution is None) == (ref.execution is None)
    if new.execution is not None:
        assert new.execution.tcp_path.tobytes() == ref.execution.tcp_path.tobytes()
        np.testing.assert_array_equal(new.execution.reached, ref.execution.reached)
    assert len(new.frames) == len(ref.frames) and (len(new.frames) > 0) == (index < cfg.clips)
    for a, b in zip(new.frames, ref.frames, strict=True):
        np.testing.assert_array_equal(a, b)


def test_reference_path_restores_the_current_path() -> None:
    from palmcast.deploy import execute, ik
    from palmcast.trials import runner

    before = (RobotScene.render_rgbd, runner.PandaIK, execute._plan_segment, ik.rotation_angle)
    with reference_path():
        assert RobotScene.render_rgbd is not before[0] and runner.PandaIK is not before[1]
    assert (RobotScene.render_rgbd, runner.PandaIK, execute._plan_segment, ik.rotation_angle) == before
