"""Issue 35: the declared fps of EPIC_100_video_info.csv is checked against the video (its container
rate, or the count of a complete rgb_frames extraction); annotation CSVs with a byte-order mark read."""

from __future__ import annotations

import csv
from pathlib import Path

from palmcast.data.epic import read_split, read_video_info
from palmcast.engine import StageContext
from stages import clip as clip_stage
from tests.fixtures_epic import (
    segment_row,
    write_csv,
    write_rgb_frames,
    write_video,
    write_video_info,
)

PARAMS = {"verbs": ["open"], "nouns": ["drawer"], "seconds": 2.0, "T": 7}


def _run(data: Path, ann: Path, out: Path, params: dict) -> dict[str, dict[str, str]]:
    ctx = StageContext("clip", params, {"epic": data, "annotations": ann}, {"clips": out}, out.parent, show_progress=False)
    try:
        clip_stage.run(ctx)
    except Exception as e:  # noqa: BLE001 - every clip rejected: the stage says so; the rejections are what we check
        assert "no usable clip" in str(e), e
        return {"_error": {"detail": str(e)}}
    with (out / "rejections.csv").open() as f:
        return {r["narration_id"]: r for r in csv.DictReader(f)}


def test_a_video_whose_container_rate_is_not_the_declared_one_is_rejected_naming_both(tmp_path: Path) -> None:
    data, ann = tmp_path / "epic", tmp_path / "ann"
    write_video(data / "P01" / "videos" / "P01_01.MP4", 300, 30.0)  # a 30 fps file ...
    write_video(data / "P01" / "videos" / "P01_02.MP4", 300, 30.0)
    write_video_info(ann / "EPIC_100_video_info.csv", {"P01_01": (599, 59.94, (160, 96)),  # ... declared 59.94
                                                       "P01_02": (300, 30.0, (160, 96))})
    write_csv(ann / "EPIC_100_train.csv", [segment_row("P01_01_0", "P01_01", 10, 100, 59.94),
                                           segment_row("P01_02_0", "P01_02", 10, 60, 30.0)])
    write_csv(ann / "EPIC_100_validation.csv", [])
    rejected = _run(data, ann, tmp_path / "out" / "clips", PARAMS)
    assert set(rejected) == {"P01_01_0"} and rejected["P01_01_0"]["reason"] == "fps_mismatch"
    detail = rejected["P01_01_0"]["detail"]
    assert "P01_01.MP4: the video runs at 30 fps but EPIC_100_video_info.csv declares 59.94 for P01_01" in detail
    assert "would span 4 s, not 2 s" in detail


def test_a_complete_rgb_frames_extraction_is_counted_against_duration_times_fps(tmp_path: Path) -> None:
    data, ann = tmp_path / "epic", tmp_path / "ann"
    write_rgb_frames(data / "P01" / "rgb_frames" / "P01_01.tar", 150, as_tar=True)  # 150 frames ...
    write_rgb_frames(data / "P01" / "rgb_frames" / "P01_02", 150, as_tar=False)
    write_video_info(ann / "EPIC_100_video_info.csv", {"P01_01": (300, 59.94, (160, 96)),  # ... said to be 300
                                                       "P01_02": (150, 59.94, (160, 96))})
    write_csv(ann / "EPIC_100_train.csv", [segment_row("P01_01_0", "P01_01", 1, 60, 59.94),
                                           segment_row("P01_02_0", "P01_02", 1, 60, 59.94)])
    write_csv(ann / "EPIC_100_validation.csv", [])
    rejected = _run(data, ann, tmp_path / "out" / "clips", {**PARAMS, "source": "rgb_frames"})
    assert set(rejected) == {"P01_01_0"} and rejected["P01_01_0"]["reason"] == "fps_mismatch"
    assert "P01_01.tar: holds 150 frames but EPIC_100_video_info.csv gives P01_01" in rejected["P01_01_0"]["detail"]


def test_csvs_saved_with_a_byte_order_mark_read_as_without(tmp_path: Path) -> None:
    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    write_csv(plain, [segment_row("P01_01_0", "P01_01", 10, 100, 59.94)])
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert read_split(marked, "train")[0].narration_id == read_split(plain, "train")[0].narration_id == "P01_01_0"
    info = tmp_path / "info.csv"
    write_video_info(info, {"P01_01": (599, 59.94, (160, 96))})
    info.write_bytes(b"\xef\xbb\xbf" + info.read_bytes())
    assert read_video_info(info)["P01_01"].fps == read_video_info(info)["P01_01"].fps > 59
