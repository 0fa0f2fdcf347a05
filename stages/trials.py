"""Stage `trials[method]`: run one method's simulated trials on the paper's table cells (sharded).

Variants (foreach): ``uncond goal uncond-30 goal-30 scene_flow random oracle``.
Inputs: ``calibration`` (calibrate's directory with calibration.json) for all;
``model`` (train[v]'s directory with checkpoint.pt) and ``features`` (with
backbone.json) for the model variants; ``labels`` (trajectories.npy, valid.npy)
for ``random``. Output ``trials``: see `palmcast.trials.outputs` (trials.csv,
examples, clips). Rerun recordings are the ``recordings`` stage's (a replay: they never
change a trial's result or key). Params: `palmcast.trials.runner.TrialsConfig`.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.engine import StageContext
from palmcast.trials.design import check_method
from palmcast.trials.outputs import merge_shards, run_shard
from palmcast.trials.results import cell_metrics, read_csv
from palmcast.trials.runner import TrialsConfig, shard_order


def run(ctx: StageContext) -> None:
    """Run this shard's slice of the method's trial plan; write ``trials/trials.csv``."""
    method = check_method(str(ctx.variant if ctx.variant is not None else ctx.params.get("method")))
    cfg = TrialsConfig.from_params({k: v for k, v in ctx.params.items() if k != "method"})
    specs = cfg.specs(method)
    if ctx.shard is not None:
        specs = ctx.shard.take(shard_order(specs, cfg.clips))  # recorded trials spread over the shards
    progress = lambda it: ctx.progress(it, total=len(specs), desc="trials")  # noqa: E731
    ctx.log_metrics(**run_shard(method, ctx.inputs, cfg, specs, Path(ctx.outputs["trials"]), progress))


def merge(ctx: StageContext) -> None:
    """Join the shards' tables (sorted, byte-stable) and example images."""
    out = Path(ctx.outputs["trials"])
    merge_shards([Path(s["trials"]) for s in ctx.shard_outputs], out)
    ctx.log_metrics(**cell_metrics(read_csv(out / "trials.csv")))  # k/n per cell, per table, in total
