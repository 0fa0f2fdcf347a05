"""The clip stage's output folder (palmcast.data.clip_output): summary, counts line, empty results."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from palmcast.data.clip_output import counts_line, require_clips, source_counts, write_output
from palmcast.data.clips import ClipConfig, ClipError, Rejection

SEGMENTS = {"read": 5, "not_in_splits": 2, "filtered_verb": 1, "filtered_noun": 1, "selected": 3,
            "empty_narration_timestamp": 0}


def row(clip_id: str, source: str) -> dict[str, str]:
    return {"clip_id": clip_id, "narration_id": clip_id, "video_id": "P01_01", "split": "train", "start_frame": "1",
            "source": source, "frames": ""}


def test_source_counts_read_the_kind_from_the_path() -> None:
    rows = [row("a", "P01/videos/P01_01.MP4"), row("b", "P01/rgb_frames/P01_02.tar"), row("c", "P01/videos/x.MP4"),
            row("d", "videos")]
    assert source_counts(rows) == {"rgb_frames": 1, "videos": 3}


def test_write_output_summary_counts_every_clip_and_rejection(tmp_path: Path) -> None:
    rej = [Rejection("past_end", "n2", "P01_01", "ends late"), Rejection("missing_video", "n3", "P01_02", "none")]
    summary = write_output(tmp_path, [row("a", "P01/videos/P01_01.MP4")], rej, dict(SEGMENTS), 7)
    assert summary == json.loads((tmp_path / "summary.json").read_text())
    assert summary["clips"] == 1 and summary["hand_frames"] == 7 and summary["selected"] == 3
    assert summary["rejections"] == {"missing_video": 1, "past_end": 1}
    line = counts_line(summary)
    assert "selected 3 -> clips 1, rejected 2" in line and "frames for hand tracking 7" in line


def test_require_clips_says_whether_filters_or_rejections_left_nothing() -> None:
    cfg = ClipConfig.from_params({"verbs": ["juggle"]})
    require_clips([row("a", "videos")], [], 1, cfg)  # clips: nothing to say
    with pytest.raises(ClipError, match=r"no segment .* matches verbs \['juggle'\] and nouns any; widen"):
        require_clips([], [], 0, cfg)
    with pytest.raises(ClipError, match=r"all 1 selected segments were rejected \(\{'past_end': 1\}\); first: late"):
        require_clips([], [Rejection("past_end", "n", "v", "late")], 1, cfg)
