"""The trials stage, run by hand on a tiny plan: rows, shards, byte-stability, input errors."""

import json

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from palmcast.engine import Shard, StageContext  # noqa: E402
from palmcast.trials.design import COLUMNS  # noqa: E402
from palmcast.trials.errors import TrialsError  # noqa: E402
from palmcast.trials.results import read_csv, state  # noqa: E402
from palmcast.world.robot import RobotScene, SceneParams  # noqa: E402
from stages import trials as stage  # noqa: E402

PARAMS = {"trials_per_cell": 1, "table3_trials": 1, "seed": 5, "suites": ["table1"], "examples": 1}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    scene = RobotScene.make("open_door", 0, SceneParams(randomize_camera=False))
    (root / "calibration").mkdir()
    (root / "calibration" / "calibration.json").write_text(json.dumps({
        "K": scene.camera_intrinsics().tolist(), "image_size": list(scene.image_size),
        "camera_to_base": scene.camera_to_base().tolist(),
    }))
    rng = np.random.default_rng(0)
    n, t = 40, 7
    traj = np.zeros((n, t, 8), np.float32)
    traj[:, :, 0] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 1] = rng.uniform(0.3, 0.7, (n, 1)) + np.cumsum(rng.normal(0, 0.02, (n, t)), 1)
    traj[:, :, 2] = 0.3
    traj[:, :, 5:8] = rng.normal(0, 0.3, (n, 1, 3))
    (root / "labels").mkdir()
    np.save(root / "labels" / "trajectories.npy", traj)
    np.save(root / "labels" / "valid.npy", np.ones((n, t), bool))
    return {"calibration": root / "calibration", "labels": root / "labels"}


def _ctx(tmp, inputs, variant="random", shard=None, params=PARAMS, name="out"):
    return StageContext(f"trials[{variant}]", dict(params), dict(inputs), {"trials": tmp / name}, tmp,
                        shard=shard, variant=variant, show_progress=False)


@pytest.mark.slow
def test_random_trials_rows_and_shards_merge_byte_identically(tmp_path, inputs):
    whole = _ctx(tmp_path, inputs)
    stage.run(whole)
    rows = read_csv(tmp_path / "out" / "trials.csv")
    assert [r["cell"] for r in rows] == ["bowl", "door", "drawer", "toaster", "veggies"]
    assert all(r["method"] == "random" and r["table"] == "table1" for r in rows)
    assert tuple(rows[0]) == COLUMNS
    assert {"bowl_x", "bowl_y", "bowl_tilt"} <= set(state(rows[0], "initial"))
    assert "hinge" in state(rows[1], "final")
    assert whole.metrics["trials"] == 5 and whole.metrics["trials_per_cpu_second"] > 0
    assert whole.metrics["gl_renderer"]  # which OpenGL drew the images: another one draws other pixels
    assert len(list((tmp_path / "out" / "examples").glob("*.png"))) == 5
    shards = []
    for i in range(2):
        c = _ctx(tmp_path, inputs, shard=Shard(i, 2), name=f"s{i}")
        stage.run(c)
        shards.append({"trials": tmp_path / f"s{i}"})
    m = StageContext("trials[random]", dict(PARAMS), dict(inputs), {"trials": tmp_path / "merged"}, tmp_path,
                     shard_outputs=shards, variant="random", show_progress=False)
    stage.merge(m)
    assert (tmp_path / "merged" / "trials.csv").read_bytes() == (tmp_path / "out" / "trials.csv").read_bytes()
    assert (m.metrics["trials"], m.metrics["successes"]) == (5, whole.metrics["successes"])  # k/n as metrics
    assert sum(v for k, v in m.metrics.items() if k.count(".") == 2 and k.endswith(".trials")) == 5
    for png in (tmp_path / "out" / "examples").iterdir():
        assert (tmp_path / "merged" / "examples" / png.name).read_bytes() == png.read_bytes()


def test_missing_inputs_and_bad_params_say_what_to_do(tmp_path, inputs):
    with pytest.raises(TrialsError, match=r"trials\[random\]\.inputs\.labels: not bound"):
        stage.run(_ctx(tmp_path, {"calibration": inputs["calibration"]}))
    with pytest.raises(TrialsError, match=r"^trials: unknown parameter \['trails'\]; valid: "):
        stage.run(_ctx(tmp_path, inputs, params={**PARAMS, "trails": 3}))
    with pytest.raises(TrialsError, match="valid methods"):
        stage.run(_ctx(tmp_path, inputs, variant="ours"))
    with pytest.raises(TrialsError, match=r"^trials\.scene\.randomize_camera: must be false"):
        stage.run(_ctx(tmp_path, inputs, params={**PARAMS, "scene": {"randomize_camera": True}}))


def test_recording_holds_the_robot_camera_paths_and_states_and_leaves_results_identical(tmp_path, inputs, monkeypatch):
    """Recordings are a replay (stage ``recordings``): the trials stage's output is the same
    with or without them, the replay reproduces the trial's row, and the recording holds the
    robot's links, joints, camera stream, paths and object state, and passes ``rerun rrd verify``."""
    import subprocess
    import sys
    from pathlib import Path

    from rerun.chunk import RrdReader

    import palmcast.trials.design as design
    from stages import recordings as rec_stage

    monkeypatch.setitem(design.SUITES, "table2", design.TABLE2[1:2])  # one cell (open door), to stay fast
    params = {**PARAMS, "suites": ["table2"]}
    stage.run(_ctx(tmp_path, inputs, variant="oracle", params=params))
    before = {p.relative_to(tmp_path / "out"): p.read_bytes() for p in (tmp_path / "out").rglob("*") if p.is_file()}
    ctx = StageContext("recordings[oracle]", {"trials": params, "recordings": {"cells": ["table2/open_door", "table1/door"], "camera_every": 4}},
                       {**inputs, "trials": tmp_path / "out"}, {"recordings": tmp_path / "rec"}, tmp_path,
                       variant="oracle", show_progress=False)
    rec_stage.run(ctx)
    after = {p.relative_to(tmp_path / "out"): p.read_bytes() for p in (tmp_path / "out").rglob("*") if p.is_file()}
    assert after == before  # the trials' results are untouched, byte for byte
    index = json.loads((tmp_path / "rec" / "index.json").read_text())
    row = read_csv(tmp_path / "out" / "trials.csv")[0]
    assert [r["file"] for r in index] == ["oracle_table2_open_door_0.rrd"]  # table1/door is not in this plan
    assert {k: v for k, v in index[0].items() if k != "file"} == row  # the replay reproduced the trial
    rrd = tmp_path / "rec" / "oracle_table2_open_door_0.rrd"
    paths = {c.entity_path for c in RrdReader(str(rrd)).store().stream()}
    assert {"/camera/initial", "/camera/initial/predicted", "/world/tcp_path", "/object/final/hinge"} <= paths
    links = {p.split("/")[3] for p in paths if p.startswith("/world/robot/")}
    assert {f"panda0_link{i}" for i in range(8)} | {"panda0_leftfinger", "panda0_rightfinger"} <= links
    assert {"/robot/joints/joint1", "/robot/joints/finger_l", "/world/camera/image/rgb", "/world/camera/image/depth",
            "/world/camera/image/predicted", "/world/camera/image/executed", "/world/paths/predicted",
            "/world/paths/executed", "/object/state/hinge", "/world/scene/door_door"} <= paths
    rerun = Path(sys.executable).with_name("rerun")
    ok = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
