"""Optional rerun recordings (``.rrd``) of trials: what the policy saw, predicted, and did.

Per trial: the initial (and goal) camera image, the predicted trajectory's
pixel path on it, the TCP targets and the executed TCP path in 3D (base frame),
and the object's state scalars at the start and the end. Recordings are for
looking at trials (``rerun FILE.rrd``); they are not byte-stable (rerun stamps
log times) and are off by default.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from palmcast.trials.runner import TrialRecord


def write_recording(rec: TrialRecord, path: Path) -> Path:
    """Write one trial's recording to ``path`` (.rrd)."""
    import rerun as rr

    r = rec.result
    stream = rr.RecordingStream("palmcast", recording_id=f"{r.method}/{r.table}/{r.cell}/{r.index}")
    stream.save(str(path))
    obs = rec.observation
    w, h = obs.calibration.image_size
    stream.set_time("step", sequence=0)
    stream.log("camera/initial", rr.Image(obs.rgb))
    if obs.goal_rgb is not None:
        stream.log("camera/goal", rr.Image(obs.goal_rgb))
    xy = np.nan_to_num(rec.trajectory[:, :2] * [w, h])  # (T, 2) pixels
    stream.log("camera/initial/predicted", rr.LineStrips2D([xy], colors=[[230, 40, 40]]))
    for when, state in (("initial", r.initial_state), ("final", r.final_state)):
        for k, v in sorted(state.items()):
            stream.log(f"object/{when}/{k}", rr.Scalars([float(v)]))
    ex = rec.execution
    if ex is not None:
        stream.log("world/targets", rr.LineStrips3D([ex.targets], colors=[[230, 40, 40]]))
        for i, p in enumerate(ex.tcp_path):
            stream.set_time("step", sequence=i)
            stream.log("world/tcp", rr.Points3D([p], radii=0.005))
        stream.log("world/tcp_path", rr.LineStrips3D([ex.tcp_path], colors=[[40, 200, 40]]))
    stream.flush()
    return Path(path)
