"""One tiny smoke world, built once per test session (shared across xdist workers through a lock)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from filelock import FileLock

# A few short videos: every task once, two shards, both fps values, small frames.
TINY_PARAMS = {
    "seed": 3,
    "clips_per_task": 1,
    "actions_per_video": [3, 4],
    "fps": [10.0, 12.5],
    "width": 320,
    "height": 180,
    "frame_sizes": [[320, 180], [240, 180]],  # 16:9 and 4:3 frames, cycled over videos
    "participants": 2,
    "validation_fraction": 0.34,
    "third_person_fraction": 0.34,
    "left_hand_fraction": 0.34,
    "gap_seconds": [0.8, 1.4],
}
OUTPUTS = ("epic", "annotations", "hands", "truth", "sheets")


def _build(root: Path) -> None:
    from palmcast.engine import Shard, StageContext
    from stages import synthesize

    shard_outputs = []
    for i in range(2):
        outs = {o: root / f"shard{i}" / o for o in OUTPUTS}
        ctx = StageContext(
            "synthesize",
            dict(TINY_PARAMS),
            {},
            outs,
            root / f"work{i}",
            shard=Shard(i, 2),
            show_progress=False,
        )
        synthesize.run(ctx)
        shard_outputs.append(outs)
    ctx = StageContext(
        "synthesize", dict(TINY_PARAMS), {}, {o: root / "world" / o for o in OUTPUTS}, root / "work_merge",
        shard_outputs=shard_outputs, show_progress=False,
    )  # fmt: skip
    synthesize.merge(ctx)
    (root / "metrics.json").write_text(json.dumps(ctx.metrics))
    (root / "done").write_text("ok")


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Output name -> path of the merged tiny world (plus ``metrics``)."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    root = shared / "palmcast_tiny_world"
    with FileLock(str(shared / "palmcast_tiny_world.lock")):
        if not (root / "done").exists():
            _build(root)
    out = {o: root / "world" / o for o in OUTPUTS}
    out["metrics"] = root / "metrics.json"
    return out


@pytest.fixture(scope="session")
def tiny_params() -> dict:
    """The tiny world's stage parameters (a copy)."""
    return json.loads(json.dumps(TINY_PARAMS))
