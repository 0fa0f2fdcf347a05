"""Round trip on a tiny smoke world: synthesize -> clip -> labels, checked against the truth."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from palmcast.engine import StageContext

# ego_locked: the world whose head follows the gaze and moves within a clip, which the ego-motion test
# needs (robot_range heads hold each action's viewpoint, a few mm of sway; tests/synth covers that world)
SYNTH = {"clips_per_task": 1, "participants": 1, "actions_per_video": [5, 5], "width": 228, "height": 128, "seed": 3,
         "viewpoints": "ego_locked"}
OUTS = ("epic", "annotations", "hands", "truth", "sheets")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from stages import clip

    synthesize = pytest.importorskip("stages.synthesize")  # the smoke world (issue 3)

    root = tmp_path_factory.mktemp("smoke")
    outs = {o: root / "syn" / o for o in OUTS}
    synthesize.run(StageContext("synthesize", SYNTH, {}, outs, root / "work", show_progress=False))
    clips = root / "clips"
    clip.run(StageContext("clip", {"seconds": 2.0, "T": 7}, {"epic": outs["epic"], "annotations": outs["annotations"]},
                          {"clips": clips}, root, show_progress=False))
    return outs | {"clips": clips, "root": root}


def run_labels(world: dict[str, Path], params: dict, name: str) -> dict:
    from stages import labels

    out = world["root"] / name
    ctx = StageContext("labels", params, {"clips": world["clips"], "hands": world["hands"], "truth": world["truth"]},
                       {"labels": out}, world["root"], show_progress=False)
    labels.run(ctx)
    return json.loads((out / "quality.json").read_text())


def test_clip_frames_equal_the_decoded_video_frames(world: dict[str, Path]) -> None:
    with (world["clips"] / "index.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 10  # one clip per task
    for row in rows:
        with av.open(str(world["epic"] / row["source"])) as c:
            video = [fr.to_ndarray(format="rgb24") for fr in c.decode(video=0)]  # sequential, all frames
        for n, rel in zip(row["frame_numbers"].split(";"), row["frames"].split(";"), strict=True):
            png = cv2.imread(str(world["clips"] / rel))[..., ::-1]
            assert np.array_equal(png, video[int(n) - 1]), (row["clip_id"], n)


def test_labels_match_truth_within_the_synthesizers_noise(world: dict[str, Path]) -> None:
    noise = json.loads((world["truth"] / "params.json").read_text())["noise"]
    q = run_labels(world, {"hand": "auto", "mirror_left": True}, "labels")
    assert q["clips_kept"] >= 8 and q["truth"]["hand_mismatch"] == 0
    t = q["truth"]
    # Palm centre: mean of 5 joints with sigma joint_sigma (m) each, seen at ~0.3-1 m with fx ~ 150 px.
    assert t["palm_px_per_frame"]["median"] < 3.0
    # Rotation: |N(0, rot_sigma^2 I3)| has mean 1.6 rot_sigma.
    assert t["rot_deg_per_frame"]["median"] < 1.6 * np.degrees(noise["rot_sigma"]) * 1.5
    assert t["rot_deg_per_frame"]["median"] > 0.5 * np.degrees(noise["rot_sigma"])  # the noise is really there
    assert t["scale_rel_error"]["median"] < 2 * noise["depth_sigma"]
    assert set(q["naming"]) <= {"video", "epic"}


def test_egomotion_brings_labels_into_the_first_frames_camera(world: dict[str, Path]) -> None:
    plain = run_labels(world, {"hand": "auto", "mirror_left": True}, "labels_plain")["truth"]
    ego = run_labels(world, {"hand": "auto", "mirror_left": True, "egomotion": True}, "labels_ego")["truth"]
    assert plain["camera_motion_px"]["mean"] > 0.5  # the head moves
    assert ego["palm_px_frame1"]["mean"] < plain["palm_px_frame1"]["mean"]
