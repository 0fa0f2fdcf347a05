"""TrialsConfig: the trials stage's nested parameters are typed once, with one default each,
and a bad value is reported under its whole parameter path with what is valid."""

from pathlib import Path

import pytest

from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.execute import ExecuteParams
from palmcast.deploy.ik import IKError, IKParams
from palmcast.trials.errors import TrialsError
from palmcast.trials.runner import TrialsConfig
from palmcast.trials.scene_flow import FlowParams, SceneFlowError
from palmcast.world.robot import RobotWorldError, SceneParams

ROOT = Path(__file__).resolve().parents[2]


def _smoke_trials_params() -> dict:
    from palmcast.engine.resolve import resolve
    from palmcast.engine.spec import load_spec

    plan = resolve(load_spec(ROOT / "pipeline.yaml", None), "smoke")
    return {k: v for k, v in plan.instances["trials[oracle]"].params.items() if k != "method"}


def test_the_smoke_profile_resolves_to_the_study_settings():
    cfg = TrialsConfig.from_params(_smoke_trials_params())
    assert isinstance(cfg.scene, SceneParams) and isinstance(cfg.execute, ExecuteParams)
    assert isinstance(cfg.execute.ik, IKParams) and isinstance(cfg.scene_flow, FlowParams)
    assert (cfg.scene.width, cfg.scene.height, cfg.scene.randomize_camera) == (320, 240, False)
    # the deploy setting the smoke report was made with
    assert (cfg.execute.depth_rule, cfg.execute.surface_rows, cfg.execute.grasp_at) == ("surface", 3, "reach")
    assert (cfg.scene_flow.horizon, cfg.scene_flow.gain) == (7, 1.0)
    assert cfg.execute == ExecuteParams() and cfg.scene_flow == FlowParams()  # one default per parameter
    assert (cfg.trials_per_cell, cfg.table3_trials, cfg.clips) == (20, 10, 1)


def test_nested_mappings_become_typed_values():
    cfg = TrialsConfig.from_params({"execute": {"depth_rule": "depth", "ik": {"max_iters": 40}},
                                    "scene_flow": {"gain": 0.5, "min_region": 10}})
    assert cfg.execute == ExecuteParams(depth_rule="depth", ik=IKParams(max_iters=40))
    assert cfg.scene_flow == FlowParams(gain=0.5, min_region=10)
    assert cfg.scene == SceneParams(randomize_camera=False)  # the fixed camera is the trials' default
    assert TrialsConfig.from_params({}) == TrialsConfig()


@pytest.mark.parametrize(("params", "error", "message"), [
    ({"execute": {"depth_rule": "x"}}, DeployInputError,
     r"^trials\.execute\.depth_rule: 'x' is not one of surface, table, depth$"),
    ({"execute": {"grasp_at": "late"}}, DeployInputError,
     r"^trials\.execute\.grasp_at: 'late' is not one of first, reach$"),
    ({"execute": {"ik": {"dt": 0}}}, IKError, r"^trials\.execute\.ik\.dt: 0 must be > 0$"),
    ({"execute": {"depth": "surface"}}, TrialsError,
     r"^trials\.execute: unknown parameter \['depth'\]; valid: \[.*'depth_rule'"),
    ({"execute": {"surface_rows": "3"}}, TrialsError, r"^trials\.execute\.surface_rows: '3' is not an int$"),
    ({"scene_flow": {"horizon": 1}}, SceneFlowError, r"^trials\.scene_flow\.horizon: 1 must be >= 2$"),
    ({"scene": {"randomize_camera": True}}, TrialsError, r"^trials\.scene\.randomize_camera: must be false"),
    ({"scene": {"fovy": 300.0}}, RobotWorldError, r"^trials\.scene\.fovy: 300.0 is outside \[10, 120\] degrees$"),
    ({"threads": 0}, TrialsError, r"^trials\.threads: 0 must be >= 1$"),
    ({"execute": "surface"}, TrialsError, r"^trials\.execute: expected a mapping of ExecuteParams parameters"),
])
def test_bad_values_name_the_parameter_path(params, error, message):
    with pytest.raises(error, match=message):
        TrialsConfig.from_params(params)


def test_a_calibration_of_another_size_names_the_params_to_align():
    from palmcast.trials.oracle import true_calibration
    from palmcast.trials.runner import check_calibration
    from palmcast.world.robot import RobotScene

    small = RobotScene.make("open_door", 0, SceneParams(width=160, height=120, randomize_camera=False))
    other = RobotScene.make("open_door", 0, SceneParams(width=200, height=150, randomize_camera=False))
    check_calibration(small, true_calibration(small))
    with pytest.raises(TrialsError, match=r"^trials\.scene\.width/height: the scene's image size \(160, 120\) "
                                          r"differs from the calibration's \(200, 150\); set calibrate\.width/height"):
        check_calibration(small, true_calibration(other))
