"""Stage `evaluate[variant]`: forecasting metrics of one trained model against three baselines.

Inputs: ``model`` (train[variant]), ``features``, ``labels``. Output ``metrics``:
``metrics.json`` (overall and per-task numbers of every method) and ``metrics.md``.
Optional input ``truth`` (smoke world): start-point error on hand-free renders of the
validation clips' first frames too. Optional input ``clips``: ``metrics/trajectories/<clip_id>.png``,
the K samples drawn over the first frame beside the labelled path, for ``figures`` validation clips.
Params: `palmcast.forecast.evaluation.EvaluateParams` (num_samples K, seed, figures, device).
The procedure and its methods: `palmcast.forecast.evaluation`.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.engine import StageContext
from palmcast.forecast.evaluation import EvaluateParams, evaluate_model
from palmcast.runtime.device import device_record, resolve_device


def run(ctx: StageContext) -> None:
    params = EvaluateParams.from_params(ctx.params)
    device = resolve_device(params.device, "evaluate.device")  # an absent GPU stops before any work
    optional = {name: Path(ctx.inputs[name]) if name in ctx.inputs else None for name in ("truth", "clips")}
    headline = evaluate_model(Path(ctx.inputs["model"]), Path(ctx.inputs["features"]), Path(ctx.inputs["labels"]),
                              optional["truth"], optional["clips"], params, ctx.variant,
                              Path(ctx.outputs["metrics"]))
    ctx.log_metrics(**headline, **device_record(device))
