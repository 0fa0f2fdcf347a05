"""Which token channels and grid the trajectory model reads, from the features' backbone.json."""

from __future__ import annotations

import json
from pathlib import Path

from palmcast.forecast.train import TrainError

TOKENS = ("all", "maps")


def token_selection(model_p: dict, features: Path) -> dict:
    """``model.tokens``: all channels, or only the world backbone's part/kind maps (backbone.json's
    ``map_channels``); a pointing model (``model.pointer``) also needs the token grid."""
    model_p = dict(model_p)
    tokens = model_p.pop("tokens", "all")
    if tokens not in TOKENS:
        raise TrainError(f"train.model.tokens={tokens!r}: valid: {', '.join(TOKENS)}")
    if tokens == "maps":
        maps = json.loads((features / "backbone.json").read_text()).get("map_channels")
        if not maps:
            raise TrainError("train.model.tokens=maps: the features have no part maps (features.backbone: world)")
        model_p["token_channels"] = list(maps)
    if model_p.get("pointer"):
        model_p["token_grid"] = list(json.loads((features / "backbone.json").read_text())["grid"])
    return model_p
