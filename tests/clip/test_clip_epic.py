"""EPIC-KITCHENS annotation reading: columns, timestamps, splits, video_info."""

from __future__ import annotations

from pathlib import Path

import pytest

from palmcast.data.epic import (
    TEST_COLUMNS,
    EpicError,
    frame_to_time,
    parse_timestamp,
    read_annotations,
    read_split,
    read_video_info,
    time_to_frame,
)
from tests.fixtures_epic import segment_row, write_csv, write_video_info


def test_timestamps_both_precisions() -> None:
    assert parse_timestamp("00:00:01.089") == pytest.approx(1.089)
    assert parse_timestamp("01:02:03.37") == pytest.approx(3723.37)
    for bad in ("1.5", "00:61:00.00", "aa:00:00.00", ""):
        with pytest.raises(ValueError):
            parse_timestamp(bad)


def test_frame_time_convention_at_59_94() -> None:
    fps = 60000 / 1001
    assert time_to_frame(0.0, fps) == 1
    assert time_to_frame(0.14, fps) == 8  # EPIC's own example: 00:00:00.14 -> frame 8
    assert frame_to_time(1, fps) == 0.0


def test_read_train_and_empty_narration_timestamp(tmp_path: Path) -> None:
    rows = [segment_row("P01_01_0", "P01_01", 8, 202, 59.94), segment_row("P01_01_1", "P01_01", 300, 400, 59.94, narration_ts="")]
    write_csv(tmp_path / "EPIC_100_validation.csv", rows)
    segs = read_annotations(tmp_path, ["validation"])
    assert [s.narration_id for s in segs] == ["P01_01_0", "P01_01_1"]
    assert segs[1].narration_timestamp is None and segs[0].narration_timestamp is not None
    assert segs[0].verb == "open" and segs[0].noun_class == 8 and segs[0].all_nouns == ("drawer",)
    assert segs[0].split == "validation"


def test_test_split_has_eight_columns(tmp_path: Path) -> None:
    rows = [segment_row("P01_01_0", "P01_01", 8, 202, 50.0)]
    write_csv(tmp_path / "EPIC_100_test_timestamps.csv", rows, TEST_COLUMNS)
    (seg,) = read_annotations(tmp_path, ["test"])
    assert seg.verb == "" and seg.verb_class is None and seg.start_frame == 8


def test_missing_column_names_file_and_column(tmp_path: Path) -> None:
    cols = tuple(c for c in segment_row("a_0", "P01_01", 1, 2, 50) if c != "verb_class")
    write_csv(tmp_path / "EPIC_100_train.csv", [segment_row("P01_01_0", "P01_01", 1, 2, 50)], cols)
    with pytest.raises(EpicError, match=r"EPIC_100_train\.csv: missing column\(s\) \['verb_class'\]"):
        read_split(tmp_path / "EPIC_100_train.csv", "train")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("start_timestamp", "0:0:1", r":3: column start_timestamp"),
        ("start_frame", "ten", r":3: column start_frame='ten' is not an integer"),
        ("stop_frame", "1", r":3: frames start=5, stop=1"),
        ("all_nouns", "__import__('os')", r":3: column all_nouns"),
        ("all_nouns", "['tap', 3]", r":3: column all_nouns=.* is not a list of str"),
        ("all_noun_classes", "[8, 'x']", r":3: column all_noun_classes=.* is not a list of int"),
    ],
)
def test_bad_rows_name_file_and_row(tmp_path: Path, field: str, value: str, message: str) -> None:
    rows = [segment_row("P01_01_0", "P01_01", 5, 20, 50), segment_row("P01_01_1", "P01_01", 5, 20, 50)]
    rows[1][field] = value
    write_csv(tmp_path / "EPIC_100_train.csv", rows)
    with pytest.raises(EpicError, match=message):
        read_split(tmp_path / "EPIC_100_train.csv", "train")


def test_unknown_split_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(EpicError, match="valid splits"):
        read_annotations(tmp_path, ["training"])
    with pytest.raises(EpicError, match="EPIC_100_train.csv: file not found"):
        read_annotations(tmp_path, ["train"])


def test_video_info_real_fps_values(tmp_path: Path) -> None:
    write_video_info(tmp_path / "info.csv", {"P01_01": (600, 59.94, (1920, 1080)), "P01_101": (500, 50.0, (456, 256)),
                                              "P02_01": (300, 29.97, (160, 96))})
    infos = read_video_info(tmp_path / "info.csv")
    assert infos["P01_01"].fps == pytest.approx(59.94005994, rel=1e-8)
    assert infos["P01_01"].num_frames == 600 and infos["P01_101"].width == 456
    (tmp_path / "bad.csv").write_text("video_id,duration,fps,resolution\nP01_01,10,nan,10x10\n")
    with pytest.raises(EpicError, match=r"bad\.csv:2: column fps='nan' is not finite"):
        read_video_info(tmp_path / "bad.csv")


@pytest.mark.parametrize("nouns,classes", [("['tap', 'water']", "[8, 10]"), ("[]", "[]"),
                                           ('["chef\'s knife"]', "[ 4 ]"), ("['a:b', 'c-d']", "[-1, 2]")])
def test_noun_lists_parse_as_python_literals(tmp_path: Path, nouns: str, classes: str) -> None:
    import ast

    row = segment_row("P01_01_0", "P01_01", 5, 20, 50) | {"all_nouns": nouns, "all_noun_classes": classes}
    write_csv(tmp_path / "EPIC_100_train.csv", [row])
    seg = read_split(tmp_path / "EPIC_100_train.csv", "train")[0]
    assert seg.all_nouns == tuple(ast.literal_eval(nouns)) and seg.all_noun_classes == tuple(ast.literal_eval(classes))
