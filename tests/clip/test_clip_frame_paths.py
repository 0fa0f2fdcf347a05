"""frame_paths: the clip stage's index.csv read back as clip_id -> frame paths, strictly."""

from pathlib import Path

import pytest

from palmcast.data.clips import ClipError, frame_paths


def test_frame_paths_are_resolved_under_the_clips_dir(tmp_path: Path) -> None:
    (tmp_path / "index.csv").write_text("clip_id,frames\nP01_01_0,frames/P01_01_0/0.png;frames/P01_01_0/1.png\n")
    assert frame_paths(tmp_path) == {"P01_01_0": [tmp_path / "frames/P01_01_0/0.png",
                                                  tmp_path / "frames/P01_01_0/1.png"]}


def test_missing_frames_column_is_one_clear_error(tmp_path: Path) -> None:
    (tmp_path / "index.csv").write_text("clip_id\nP01_01_0\n")
    with pytest.raises(ClipError, match=r"index.csv: missing column\(s\) \['frames'\]"):
        frame_paths(tmp_path)
