"""The oracle reaches the goal (Table 2's criterion) on the free-object cells, as the trials stage runs them.

Regression test: the veggies sweep used to stop the blade 2 cm past the goal, so the pushed
pile (which rests 2-5 cm in front of the blade) overshot the goal by more than
``goal_progress`` of the offset: 8/20 on the smoke report's Table 2 move veggies cell.
"""


import numpy as np
import pytest

from palmcast.deploy.ik import PandaIK  # noqa: E402
from palmcast.trials.design import TrialSpec, cell_by_key, trial_seed  # noqa: E402
from palmcast.trials.oracle import true_calibration  # noqa: E402
from palmcast.trials.policies import OraclePolicy  # noqa: E402
from palmcast.trials.runner import TrialsConfig, run_trial  # noqa: E402
from palmcast.world.robot import RobotScene  # noqa: E402

# pipeline.yaml's trials scene: 320x240, the fixed camera (TrialsConfig's default); the deploy
# setting this regression test was written against (depth at the first row's pixel, grasp at
# row 1: the oracle's script starts at the contact)
CFG = TrialsConfig.from_params({"scene": {"width": 320, "height": 240},
                                "execute": {"depth_rule": "depth", "surface_rows": 0, "grasp_at": "first"}})
N_TRIALS = 20


@pytest.fixture(scope="module")
def ik() -> PandaIK:
    return PandaIK(CFG.execute.ik)


def _progress(rec) -> float:
    """How far the free objects' centroid got towards the goal, as a fraction of the offset."""
    ex, off = rec.execution, np.asarray(rec.observation.scene.layout.goal_offset)
    keys = sorted(ex.initial_state.poses)
    c0 = np.mean([ex.initial_state.poses[k][:2] for k in keys], axis=0)
    c1 = np.mean([ex.final_state.poses[k][:2] for k in keys], axis=0)
    return float((c1 - c0) @ off / (off @ off))


@pytest.mark.parametrize("cell_key", ["table2/move_veggies", "table2/move_bowl"])
def test_oracle_reaches_the_goal_in_90_percent(cell_key: str, ik: PandaIK) -> None:
    cell = cell_by_key(cell_key)
    assert cell.criterion == "goal"
    wins, progress = [], []
    for i in range(N_TRIALS):
        spec = TrialSpec(cell, i, cell.tasks[i % len(cell.tasks)], trial_seed(CFG.seed, cell, i))
        scene = RobotScene.make(spec.task, spec.seed, CFG.scene, preset=cell.scene)
        rec = run_trial("oracle", spec, OraclePolicy(), true_calibration(scene), CFG, ik)
        wins.append(rec.result.success)
        progress.append(round(_progress(rec), 2))
    assert np.mean(wins) >= 0.9, (cell_key, wins, progress)
    # the centroid lands near the goal, not beyond it (the old sweep overshot to 1.3-1.7)
    assert 0.75 <= float(np.median(progress)) <= 1.25, (cell_key, progress)
