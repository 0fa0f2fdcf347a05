"""The stage unsharded gives the same dataset as sharded + merge."""

from __future__ import annotations

from pathlib import Path

import pytest

from palmcast.engine import StageContext
from stages import synthesize


@pytest.mark.slow
def test_unsharded_run_equals_sharded_merge(
    tiny_world: dict[str, Path], tiny_params: dict, tmp_path: Path
) -> None:
    outs = {o: tmp_path / "out" / o for o in synthesize.OUTPUTS}
    (tmp_path / "work").mkdir()
    ctx = StageContext("synthesize", tiny_params, {}, outs, tmp_path / "work", show_progress=False)
    synthesize.run(ctx)
    for name in ("EPIC_100_train.csv", "EPIC_100_validation.csv", "EPIC_100_video_info.csv"):
        assert (outs["annotations"] / name).read_bytes() == (
            tiny_world["annotations"] / name
        ).read_bytes()
    assert sorted(p.name for p in outs["annotations"].iterdir()) == sorted(
        ["EPIC_100_train.csv", "EPIC_100_validation.csv", "EPIC_100_video_info.csv"]
    )
    for name in ("videos.json", "actions.json", "params.json"):
        assert (outs["truth"] / name).read_bytes() == (tiny_world["truth"] / name).read_bytes()
    mp4s = sorted(outs["epic"].rglob("*.MP4"))
    assert mp4s and all(
        p.read_bytes() == (tiny_world["epic"] / p.relative_to(outs["epic"])).read_bytes()
        for p in mp4s
    )
    assert sorted(p.name for p in outs["sheets"].iterdir()) == sorted(
        p.name for p in tiny_world["sheets"].iterdir()
    )
    assert ctx.metrics["min_clips_per_task"] >= 1
