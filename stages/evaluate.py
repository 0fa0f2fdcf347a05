"""Stage `evaluate[variant]`: forecasting metrics of one trained model against three baselines.

Inputs: ``model`` (train[variant]), ``features``, ``labels``. Output ``metrics``:
``metrics.json`` (overall and per-task numbers of every method) and ``metrics.md``.
Optional input ``truth`` (smoke world): start-point error on hand-free renders of the
validation clips' first frames too. Optional input ``clips``: ``metrics/trajectories/<clip_id>.png``,
the K samples drawn over the first frame beside the labelled path, for ``figures`` validation clips.
Optional input ``robot_views`` (robot_views.views): the contact in the robot's view on the trials'
images against a constant and nearest neighbours.
Params: `palmcast.forecast.evaluation.EvaluateParams` (num_samples K, seed, figures, device, contact_row,
threads: pinned, so the metrics do not depend on the worker's thread count).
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
    optional = {name: Path(ctx.inputs[name]) if name in ctx.inputs else None
                for name in ("truth", "clips", "robot_views")}
    headline = evaluate_model(Path(ctx.inputs["model"]), Path(ctx.inputs["features"]), Path(ctx.inputs["labels"]),
                              optional["truth"], optional["clips"], params, ctx.variant,
                              Path(ctx.outputs["metrics"]), optional["robot_views"])
    ctx.log_metrics(**headline, **device_record(device))
