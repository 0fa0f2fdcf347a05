"""Issue 35: a FrankMocap run that stopped part-way: the sampled frames without a pickle are counted
and named per video (quality.json, the stage log, the rejections and the failure line)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from palmcast.engine import StageContext
from palmcast.hands import LabelError
from stages import labels as labels_stage
from tests.fixtures_epic import pickle_name
from tests.labels.test_labels_stage import FRAMES, build

PARAMS = {"hand": "auto", "mirror_left": True, "egomotion": False}


def _run(root: Path, clips: Path, hands: Path) -> Path:
    out = root / "out" / "labels"
    ctx = StageContext("labels", PARAMS, {"clips": clips, "hands": hands}, {"labels": out}, root, show_progress=False)
    labels_stage.run(ctx)
    return out


def test_missing_pickles_are_counted_and_named_per_video(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    clips, hands = build(tmp_path)
    gone = [pickle_name(n, "video") for n in FRAMES[3:6]]  # P01_01_0's sampled frames 4..6: a gap too long
    for name in gone:
        (hands / "P01_01" / "mocap" / name).unlink()
    out = _run(tmp_path, clips, hands)
    q = json.loads((out / "quality.json").read_text())
    assert q["missing_pickles"] == 3
    assert q["missing_pickles_by_video"] == {"P01_01": {"missing": 3, "sampled": 14, "first": sorted(gone)}}
    log = capsys.readouterr().out
    assert f"labels: sampled frames without a FrankMocap pickle: P01_01: 3 of 14 (e.g. {sorted(gone)[0]})" in log
    rej = (out / "rejections.csv").read_text()
    assert "3 of 7 sampled frames have no pickle in" in rej and gone[0] in rej


def test_when_no_clip_is_left_the_failure_line_names_the_missing_pickles(tmp_path: Path) -> None:
    clips, hands = build(tmp_path)
    for d in hands.glob("*/mocap"):  # a run that stopped after the first frame of each video
        for p in sorted(d.glob("*_prediction_result.pkl"))[1:]:
            p.unlink()
    with pytest.raises(LabelError) as e:
        _run(tmp_path, clips, hands)
    line = str(e.value)
    assert len(line.splitlines()) == 1 and "labels: no clip kept a trajectory" in line
    assert "sampled frames without a FrankMocap pickle: P01_01: " in line and "missing_pickles_by_video" in line
