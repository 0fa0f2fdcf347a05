"""Trial clips: an oracle trial recorded as a GIF shows the robot moving, and the bytes are stable."""


import numpy as np
import pytest
from PIL import Image

from palmcast.trials.design import TrialSpec, cell_by_key, trial_seed  # noqa: E402
from palmcast.trials.errors import TrialsError  # noqa: E402
from palmcast.trials.movie import write_gif  # noqa: E402
from palmcast.trials.oracle import true_calibration  # noqa: E402
from palmcast.trials.policies import OraclePolicy  # noqa: E402
from palmcast.trials.runner import TrialsConfig, run_trial  # noqa: E402
from palmcast.world.robot import RobotScene  # noqa: E402


def _record(cfg: TrialsConfig, index: int):
    cell = cell_by_key("table1/drawer")
    spec = TrialSpec(cell, index, cell.tasks[0], trial_seed(cfg.seed, cell, index))
    scene = RobotScene.make(spec.task, spec.seed, cfg.scene, preset=cell.scene)
    return run_trial("oracle", spec, OraclePolicy(), true_calibration(scene), cfg)


def test_first_trials_of_a_cell_are_recorded_at_clip_fps_and_written_byte_stable(tmp_path):
    cfg = TrialsConfig.from_params({"scene": {"width": 160, "height": 120}, "clips": 1, "clip_fps": 4.0})
    rec = _record(cfg, 0)
    assert rec.frames and rec.frames[0].shape == (60, 80, 3)  # half size
    dt = rec.observation.scene.model.opt.timestep * cfg.execute.control_every
    sim_seconds = len(rec.execution.tcp_path) * dt
    assert abs(len(rec.frames) - sim_seconds * cfg.clip_fps) <= 2  # one frame per 1/fps simulated seconds
    assert np.abs(rec.frames[-1].astype(int) - rec.frames[0].astype(int)).mean() > 1  # the arm moved
    assert not _record(cfg, 1).frames  # index 1 >= clips: not recorded
    a = write_gif(rec.frames, tmp_path / "a.gif", 4.0, "oracle drawer#0 ok")
    b = write_gif(rec.frames, tmp_path / "b.gif", 4.0, "oracle drawer#0 ok")
    assert a.read_bytes() == b.read_bytes()
    with Image.open(a) as im:
        assert im.n_frames == len(rec.frames) and im.info["duration"] == 250
    with pytest.raises(TrialsError, match="no frames"):
        write_gif([], tmp_path / "c.gif")
    with pytest.raises(TrialsError, match="clip_fps"):
        TrialsConfig(clip_fps=0)
