"""Stage `report`: the paper's tables filled from every method's trials, figures, provenance.

Inputs (any may be unbound; the report says what is missing): ``trials[<method>]``
(trials' directories, e.g. bound as ``trials[*].trials``), ``metrics[<variant>]``
(evaluate: metrics.json, metrics.md), ``model[<variant>]`` (train: loss.csv),
``calibration`` (calibration.json), ``labels`` (quality.json), ``recordings[<method>]``
(the recordings stage: .rrd files and index.json, copied to ``recordings/``),
``label_preview`` (contact sheets of labelled clips), ``paper``
(data/paper_results.yaml). Output ``report``: ``report.md`` and PNG figures,
byte-stable (no wall times, hosts or commits). Params: ``profile`` (printed),
``examples_per_method``. The library: `palmcast.report`.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.engine import StageContext
from palmcast.report import build
from palmcast.report.headline import headline_metrics
from palmcast.report.inputs import collect, variants


def run(ctx: StageContext) -> None:
    """Read every bound input, build ``report/report.md`` and its figures."""
    inp = collect(ctx.inputs, ctx.input_keys, ctx.input_params, str(ctx.params.get("profile", "unnamed")),
                  int(ctx.params.get("examples_per_method", 3)))
    build(inp, Path(ctx.outputs["report"]))
    ctx.log_metrics(trials=len(inp.rows), methods=len(variants(ctx.inputs, "trials")), **headline_metrics(inp.rows, inp.metrics))
