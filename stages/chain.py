"""Stage `chain`: the localisation chain of the world backbone, link by link (palmcast.probes.chain).

Inputs: ``features`` (backbone.json and the world checkpoint beside it), ``labels``, ``clips`` (the
first frames, re-made as the features stage makes them) and ``robot_views`` (the trials' views and
the oracle's contacts; nothing is fitted on them). Params: ``[features, chain]``: the features
stage's hand removal settings, and ``chain``: ``row`` (the contact pose, 1-based), ``radius``.
Output ``chain``: ``chain.json``, ``chain.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

from palmcast.engine import StageContext
from palmcast.features import load_backbone
from palmcast.probes.chain import chain
from palmcast.probes.chain_inputs import human_side, robot_side
from palmcast.report.chain import markdown
from palmcast.runtime.threads import pin_threads


def run(ctx: StageContext) -> None:
    features = dict(ctx.params.get("features") or {})
    p = dict(ctx.params.get("chain") or {})
    row, radius = int(p.get("row", 3)), float(p.get("radius", 0.05))
    pin_threads(int(p.get("threads", 2)))
    backbone = load_backbone(Path(ctx.inputs["features"]) / "backbone.json")  # once, for both sides
    human = human_side(Path(ctx.inputs["clips"]), Path(ctx.inputs["labels"]), backbone, features, row)
    rec = chain(human, robot_side(Path(ctx.inputs["robot_views"]), backbone), radius)
    rec["row"] = row
    out = Path(ctx.outputs["chain"])
    out.mkdir(parents=True, exist_ok=True)
    (out / "chain.json").write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    (out / "chain.md").write_text(markdown(rec))
    ctx.log_metrics(handle_within_radius=rec["hand_removal"]["handle_within_radius"],
                    in_domain_gain=round(rec["in_domain"]["gain"], 3), transfer_gain=round(rec["transfer"]["gain"], 3))
