"""The deploy path must execute a perfect forecast of a human clip (ready pose first, contact at row 3)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from palmcast.probes.deploy import probe, start_tolerance
from palmcast.trials.oracle import human_shaped_trajectory, oracle_trajectory, true_calibration
from palmcast.trials.runner import TrialsConfig
from palmcast.world.robot import RobotScene

_SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "deploy_probe.py"
_spec = importlib.util.spec_from_file_location("deploy_probe_script", _SCRIPT)
deploy_probe_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(deploy_probe_script)

OLD = {"depth_rule": "depth", "grasp_at": "first"}
NEW = {"depth_rule": "surface", "surface_rows": 3, "grasp_at": "reach"}


def test_human_shaped_rows_start_in_front_and_end_on_the_oracle():
    cfg = TrialsConfig.from_params({"scene": {"width": 320, "height": 240}})
    scene = RobotScene.make("open_top_drawer", 3, cfg.scene)
    calib = true_calibration(scene)
    h = human_shaped_trajectory(scene, calib, horizon=7, approach_rows=2)
    o = oracle_trajectory(scene, calib, horizon=5)
    assert h.shape == (7, 8)
    np.testing.assert_allclose(h[2:], o, atol=1e-9)  # rows 3..7 are the oracle's 5-row script
    assert h[0, 2] > h[2, 2]  # the ready pose is nearer the camera than the contact (larger scale)
    with pytest.raises(ValueError, match="approach_rows"):
        human_shaped_trajectory(scene, calib, horizon=7, approach_rows=6)


@pytest.mark.slow
def test_surface_rule_and_grasp_on_reach_execute_a_human_clip():
    res = probe({"old": OLD, "new": NEW}, trials_per_cell=1, cells=("open_drawer", "open_door", "close_door"))
    old, new = res.counts["old"], res.counts["new"]
    assert new == {"open_drawer": (1, 1), "open_door": (1, 1), "close_door": (1, 1)}
    # the former setting (depth at the ready pose's pixel, grasp only at row 1) fails them
    assert old["open_drawer"] == (0, 1) and old["open_door"] == (0, 1)
    table = res.markdown()
    assert "| new | 1/1 | 1/1 | 1/1 | 3/3 |" in table


@pytest.mark.slow
def test_a_forecast_shifted_off_the_handle_no_longer_opens_the_drawer():
    res = start_tolerance([0.0, 0.15], trials_per_cell=2, cells=("open_drawer",))
    assert res.counts["0"] == {"open_drawer": (2, 2)}
    assert res.counts["0.15"] == {"open_drawer": (0, 2)}  # 0.15 of the image off: no grasp on the handle
    assert res.markdown().splitlines()[0].startswith("| start shifted by (x/W, y/H) | open_drawer |")


def test_start_tolerance_refuses_negative_offsets_and_the_script_says_so(capsys):
    with pytest.raises(ValueError, match="offsets"):
        start_tolerance([0.0, -0.1], trials_per_cell=1, cells=("open_drawer",))
    with pytest.raises(SystemExit) as exc:
        deploy_probe_script.main(["--start-offsets", "0,x"])
    assert exc.value.code == 2 and "--start-offsets '0,x'" in capsys.readouterr().err
