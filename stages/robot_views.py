"""Stage `robot_views`: the trials' initial (and goal) images with the oracle's contact pixel.

No inputs: the robot world is simulated in every profile. Output ``views``: ``views.csv``
and ``images/`` (layout in `palmcast.trials.views`). Params: `palmcast.trials.views.ViewsConfig`
(``views_per_cell``, ``seed`` — the trials' base seed, so the views are the first trials'
scenes — and ``scene``, which must match the trials' camera). evaluate scores forecasts on it.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.engine import StageContext
from palmcast.trials.views import ViewsConfig, render_views


def run(ctx: StageContext) -> None:
    cfg = ViewsConfig.from_params(dict(ctx.params))
    ctx.log_metrics(**render_views(cfg, Path(ctx.outputs["views"]),
                                   lambda it: ctx.progress(it, desc="robot_views")))
