"""synthesize: render the smoke world's human videos in EPIC-KITCHENS and FrankMocap formats.

Params: see ``palmcast.synth.dataset.SynthParams`` (seed, clips_per_task,
actions_per_video, fps, width, height, participants, validation_fraction,
third_person_fraction, left_hand_fraction, gap_seconds, pickle_margin,
min_visible, noise{joint_sigma, depth_sigma, rot_sigma, bbox_jitter, dropout}).
Outputs: ``epic``, ``annotations``, ``hands``, ``truth``, ``sheets``
(docs/interfaces.md). Sharded by video: each shard records
``ctx.shard.take(plan)``; ``merge`` joins them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault(
    "LP_NUM_THREADS", "1"
)  # Mesa llvmpipe: one thread per shard process renders fastest

from palmcast.engine import StageContext  # noqa: E402
from palmcast.synth.dataset import (  # noqa: E402
    ShardDirs,
    SynthParams,
    merge_shards,
    params_dict,
    plan_dataset,
    record_shard,
)

OUTPUTS = ("epic", "annotations", "hands", "truth", "sheets")


def _dirs(paths: dict[str, Path]) -> ShardDirs:
    return ShardDirs(*(Path(paths[o]) for o in OUTPUTS))


def run(ctx: StageContext) -> None:
    """Record this shard's videos (all videos when the stage is not sharded)."""
    params = SynthParams.from_params(ctx.params)
    plans = plan_dataset(params)
    out = _dirs(ctx.outputs)
    if ctx.shard is not None:
        summary = record_shard(
            params, ctx.shard.take(plans), out, lambda xs: ctx.progress(xs, len(xs), "synthesize")
        )
        ctx.log_metrics(
            videos=len(summary["videos"]), frames=summary["frames"], pickles=summary["pickles"]
        )
        return
    thumbs = Path(ctx.workdir) / "thumbnails"
    shard = ShardDirs(out.epic, out.annotations, out.hands, out.truth, thumbs)
    record_shard(params, plans, shard, lambda xs: ctx.progress(xs, len(xs), "synthesize"))
    _finish(ctx, params, [shard], out, link_trees=False)
    (out.annotations / "shard.json").unlink()


def merge(ctx: StageContext) -> None:
    """Join the shards' videos, pickles and truth; write the CSVs and contact sheets."""
    params = SynthParams.from_params(ctx.params)
    _finish(ctx, params, [_dirs(s) for s in ctx.shard_outputs], _dirs(ctx.outputs), link_trees=True)


def _finish(
    ctx: StageContext,
    params: SynthParams,
    shards: list[ShardDirs],
    out: ShardDirs,
    link_trees: bool,
) -> None:
    summary = merge_shards(shards, out, link_trees=link_trees)
    (out.truth / "params.json").write_text(
        json.dumps(params_dict(params), indent=1, sort_keys=True) + "\n"
    )
    ctx.log_metrics(
        videos=summary["videos"], clips=summary["clips"], frames=summary["frames"],
        pickles=summary["pickles"], detected=summary["detected"],
        min_clips_per_task=min(summary["per_task"].values()),
    )  # fmt: skip
