"""End to end through the deploy path: the oracle succeeds, random trajectories do not."""


import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from palmcast.deploy.errors import DeployInputError  # noqa: E402
from palmcast.deploy.execute import ExecuteParams, execute_trajectory  # noqa: E402
from palmcast.deploy.ik import PandaIK  # noqa: E402
from palmcast.trials.oracle import oracle_trajectory, true_calibration  # noqa: E402
from palmcast.world.robot import TASKS, RobotScene, SceneParams  # noqa: E402

SMALL = SceneParams(width=160, height=120)
# The deploy setting these tests were written against: depth at the first row's pixel, grasp at
# row 1 (the oracle's script starts at the contact; the study's defaults serve human-shaped forecasts).
AT_CONTACT = ExecuteParams(depth_rule="depth", surface_rows=0, grasp_at="first")


@pytest.fixture(scope="module")
def ik() -> PandaIK:
    return PandaIK()


def _oracle_trial(task: str, seed: int, params: SceneParams, ik: PandaIK) -> bool:
    scene = RobotScene.make(task, seed, params)
    _, depth = scene.render_rgbd()
    calib = true_calibration(scene)
    h = oracle_trajectory(scene, calib)
    return execute_trajectory(scene, h, calib, AT_CONTACT, depth_image=depth, ik=ik).success


def _random_rows(rng: np.random.Generator, horizon: int = 7) -> np.ndarray:
    """A hand-like random trajectory: random start pixel, random-walk motion, slowly turning hand."""
    xy = rng.uniform(0.1, 0.9, 2) + np.cumsum(rng.normal(0, 0.03, (horizon, 2)), axis=0)
    s = 0.15 * np.exp(np.cumsum(rng.normal(0, 0.05, horizon)))
    r0 = Rotation.random(random_state=int(rng.integers(1 << 30)))
    turns = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.1, (horizon, 3)), axis=0))
    rv = (turns * r0).as_rotvec()
    return np.column_stack([np.clip(xy, 0.02, 0.98), s, np.zeros((horizon, 2)), rv])


def test_oracle_succeeds_on_every_task(ik: PandaIK) -> None:
    wins = {t: [_oracle_trial(t, seed, SMALL, ik) for seed in range(2)] for t in TASKS}
    assert all(any(v) for v in wins.values()), wins
    assert np.mean([w for v in wins.values() for w in v]) >= 0.9, wins


def test_random_trajectories_rarely_succeed(ik: PandaIK) -> None:
    rng = np.random.default_rng(0)
    wins = []
    for task in TASKS:
        for seed in range(2):
            scene = RobotScene.make(task, 500 + seed, SMALL)
            _, depth = scene.render_rgbd()
            calib = true_calibration(scene)
            try:
                r = execute_trajectory(scene, _random_rows(rng), calib, AT_CONTACT, depth_image=depth, ik=ik)
                wins.append(r.success)
            except DeployInputError:
                wins.append(False)
    assert np.mean(wins) <= 0.2


def test_execution_is_deterministic(ik: PandaIK) -> None:
    out = []
    for _ in range(2):
        scene = RobotScene.make("open_bottom_drawer", 4, SMALL)
        _, depth = scene.render_rgbd()
        calib = true_calibration(scene)
        r = execute_trajectory(
            scene, oracle_trajectory(scene, calib), calib, AT_CONTACT, depth_image=depth, ik=ik
        )
        out.append((r.final_state.as_vector(), r.tcp_path))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


@pytest.mark.slow
def test_oracle_at_least_90_percent_per_task_fixed_camera(ik: PandaIK) -> None:
    """The paper's 20 trials per task, the trials' fixed (calibrated) camera."""
    fixed = SceneParams(width=160, height=120, randomize_camera=False)
    rates = {t: np.mean([_oracle_trial(t, 1000 + s, fixed, ik) for s in range(20)]) for t in TASKS}
    assert min(rates.values()) >= 0.9, rates


def test_relative_orientation_starts_at_the_default_grasp() -> None:
    from palmcast.deploy.execute import default_grasp, tcp_targets

    scene = RobotScene.make("open_top_drawer", 0, SMALL)
    _, depth = scene.render_rgbd()
    calib = true_calibration(scene)
    h = oracle_trajectory(scene, calib)
    _, rot = tcp_targets(scene, h, calib, ExecuteParams(depth_rule="depth", orientation="relative"), depth)
    np.testing.assert_allclose(rot[0], default_grasp("drawers"), atol=1e-9)
    for r in rot:
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
