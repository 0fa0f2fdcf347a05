"""Stage `recordings[method]`: rerun recordings of a few of a method's trials, by replaying them.

Params: ``[trials, recordings]``: the trials' params (`TrialsConfig`) and ``recordings``:
``cells`` (cell keys such as ``table1/drawer``), ``index`` (default 0), ``camera_every``
(control steps between camera frames, default 2). Inputs: the trials stage's
(``calibration``; ``model``, ``features`` for the model variants; ``labels`` for ``random``)
and ``trials`` (its output, for the check). Output ``recordings``:
``<method>_<table>_<cell>_<index>.rrd`` and ``index.json``. The procedure: `palmcast.trials.replay`.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.engine import StageContext
from palmcast.trials.design import check_method
from palmcast.trials.replay import record_trials


def run(ctx: StageContext) -> None:
    method = check_method(str(ctx.variant))
    n = record_trials(method, ctx.inputs, dict(ctx.params.get("trials") or {}), dict(ctx.params.get("recordings") or {}),
                      Path(ctx.outputs["recordings"]), lambda it: ctx.progress(it, desc="recordings"))
    ctx.log_metrics(recordings=n)
