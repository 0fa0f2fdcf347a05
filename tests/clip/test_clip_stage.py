"""The clip stage end to end on a tiny EPIC tree: frames, index, rejections, shards."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import cv2
import pytest

from palmcast.data.clips import ClipConfig, ClipError, clip_frames
from palmcast.engine import Shard, StageContext
from stages import clip as clip_stage
from tests.fixtures_epic import (
    decode_index,
    segment_row,
    write_csv,
    write_rgb_frames,
    write_video,
    write_video_info,
)

VIDEOS = {"P01_01": (150, 59.94, "libx264"), "P01_102": (120, 50.0, "mpeg4"), "P02_01": (80, 29.97, "mp4v")}
PARAMS = {"verbs": ["open", "close"], "nouns": ["drawer", "door"], "seconds": 2.0, "T": 7}


@pytest.fixture(scope="module")
def epic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("epic")
    data, ann = root / "EPIC-KITCHENS", root / "annotations"
    for vid, (n, fps, codec) in VIDEOS.items():
        write_video(data / vid.split("_")[0] / "videos" / f"{vid}.MP4", n, fps, codec)
    write_video_info(ann / "EPIC_100_video_info.csv",
                     {v: (n, fps, (160, 96)) for v, (n, fps, _) in VIDEOS.items()} | {"P03_01": (500, 50.0, (160, 96))})
    train = [
        segment_row("P01_01_0", "P01_01", 10, 100, 59.94),                       # ok, 59.94 fps
        segment_row("P01_01_1", "P01_01", 25, 90, 59.94, "close", "door"),       # ok, overlapping
        segment_row("P01_01_2", "P01_01", 60, 90, 59.94),                        # runs past the end
        segment_row("P01_01_3", "P01_01", 5, 9, 59.94, "take", "knife"),         # filtered out
        segment_row("P01_102_0", "P01_102", 1, 60, 50.0, "close", "drawer"),     # ok, 50 fps
        segment_row("P03_01_0", "P03_01", 1, 60, 50.0),                          # video missing
        segment_row("P01_102_1", "P01_102", 500, 600, 50.0),                     # beyond the video
    ]
    val = [segment_row("P02_01_0", "P02_01", 3, 30, 29.97, narration_ts=""),   # ok, 29.97, no narration ts
           segment_row("P02_01_1", "P02_01", 1, 30, 29.97, "open", "fridge")]  # filtered out
    write_csv(ann / "EPIC_100_train.csv", train)
    write_csv(ann / "EPIC_100_validation.csv", val)
    return data, ann


def run_stage(epic: tuple[Path, Path], out: Path, params: dict, shard: Shard | None = None) -> Path:
    ctx = StageContext("clip", params, {"epic": epic[0], "annotations": epic[1]}, {"clips": out}, out.parent,
                       shard=shard, show_progress=False)
    clip_stage.run(ctx)
    return out


def read_index(out: Path) -> list[dict[str, str]]:
    with (out / "index.csv").open() as f:
        return list(csv.DictReader(f))


def digest_tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_clip_frames_evenly_spaced_over_two_seconds() -> None:
    cfg = ClipConfig()
    assert clip_frames(10, 60000 / 1001, cfg) == (10, 30, 50, 70, 90, 110, 130)
    assert clip_frames(1, 50.0, cfg) == (1, 18, 34, 51, 68, 84, 101)
    assert clip_frames(1, 10.0, ClipConfig(offset=0.5)) == (6, 9, 13, 16, 19, 23, 26)


def test_stage_writes_frames_index_and_rejections(epic: tuple[Path, Path], tmp_path: Path) -> None:
    out = run_stage(epic, tmp_path / "clips", PARAMS)
    rows = read_index(out)
    assert [r["clip_id"] for r in rows] == ["P01_01_0", "P01_01_1", "P01_102_0", "P02_01_0"]
    for r in rows:
        numbers = [int(n) for n in r["frame_numbers"].split(";")]
        assert len(numbers) == 7 and numbers[0] == int(r["start_frame"])
        fps = float(r["fps"])
        stamps = [float(t) for t in r["timestamps"].split(";")]
        assert stamps[-1] - stamps[0] == pytest.approx(2.0, abs=1 / fps)
        for n, rel in zip(numbers, r["frames"].split(";"), strict=True):
            img = cv2.imread(str(out / rel))
            assert img.shape == (96, 160, 3)
            assert decode_index(img[..., ::-1]) == n - 1  # the frame asked for, not a neighbour
    assert rows[3]["split"] == "validation" and rows[0]["verb"] == "open" and rows[1]["noun"] == "door"
    with (out / "rejections.csv").open() as f:
        rejected = {r["narration_id"]: r for r in csv.DictReader(f)}
    assert {k: v["reason"] for k, v in rejected.items()} == {
        "P01_01_2": "past_end", "P03_01_0": "missing_video", "P01_102_1": "frames_beyond_video"}
    assert "EPIC_100_train.csv:8: start_frame 500 is beyond the video" in rejected["P01_102_1"]["detail"]


def test_stage_is_deterministic_and_shards_merge_to_the_same_output(epic: tuple[Path, Path], tmp_path: Path) -> None:
    whole = run_stage(epic, tmp_path / "whole" / "clips", PARAMS)
    again = run_stage(epic, tmp_path / "again" / "clips", PARAMS)
    assert digest_tree(whole) == digest_tree(again)
    shards = [{"clips": run_stage(epic, tmp_path / f"s{i}" / "clips", PARAMS, Shard(i, 2))} for i in range(2)]
    assert {len(read_index(s["clips"])) for s in shards} != {0}
    for s in shards:  # the engine publishes shard artifacts read-only
        for p in sorted(s["clips"].rglob("*"), reverse=True):
            p.chmod(0o555 if p.is_dir() else 0o444)
    merged = tmp_path / "merged" / "clips"
    ctx = StageContext("clip", PARAMS, {"epic": epic[0], "annotations": epic[1]}, {"clips": merged}, tmp_path,
                       shard_outputs=shards, show_progress=False)
    clip_stage.merge(ctx)
    assert digest_tree(merged) == digest_tree(whole)


def test_resize_and_rgb_frames_source(epic: tuple[Path, Path], tmp_path: Path) -> None:
    data = tmp_path / "EPIC"
    write_rgb_frames(data / "P01" / "rgb_frames" / "P01_01.tar", 150, as_tar=True)
    write_rgb_frames(data / "P01" / "rgb_frames" / "P01_102", 120, as_tar=False)
    out = run_stage((data, epic[1]), tmp_path / "clips", PARAMS | {"source": "rgb_frames", "image_size": [80, 48]})
    rows = read_index(out)
    assert [r["clip_id"] for r in rows] == ["P01_01_0", "P01_01_1", "P01_102_0"]
    assert rows[0]["source"] == "P01/rgb_frames/P01_01.tar" and rows[2]["source"] == "P01/rgb_frames/P01_102"
    assert rows[0]["width"] == "160"  # native size of the source frames
    assert cv2.imread(str(out / rows[0]["frames"].split(";")[0])).shape == (48, 80, 3)


def test_nothing_usable_fails_with_reasons(epic: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(ClipError, match=r"no segment .* matches verbs \['juggle'\]"):
        run_stage(epic, tmp_path / "a" / "clips", {"verbs": ["juggle"]})
    with pytest.raises(ClipError, match=r"no usable clip: all 7 selected segments were rejected \(\{'frames_beyond_video': 1, 'missing_video': 5, 'past_end': 1\}\); first: .*EPIC_100_train.csv:4"):
        run_stage((tmp_path / "empty", epic[1]), tmp_path / "b" / "clips", PARAMS)


def test_bad_params_name_the_valid_ones() -> None:
    with pytest.raises(ClipError, match=r"^clip: unknown parameter \['fps'\]; valid"):
        ClipConfig.from_params({"fps": 30})
    with pytest.raises(ClipError, match="^clip.source: 'frames' is not one of videos, rgb_frames$"):
        ClipConfig.from_params({"source": "frames"})
    with pytest.raises(ClipError, match="^clip.T: 1 must be an integer >= 2$"):
        ClipConfig.from_params({"T": 1})
    with pytest.raises(ClipError, match="^clip.T: 2.5 is not an int$"):
        ClipConfig.from_params({"T": 2.5})


def test_engine_shard_count_in_params_is_accepted() -> None:
    assert ClipConfig.from_params({"shards": 2, "T": 5}).T == 5
