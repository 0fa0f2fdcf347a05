"""train.model.tokens and train.model.pointer read the features' backbone.json."""

from __future__ import annotations

import json

import pytest

from palmcast.forecast.tokens import token_selection
from palmcast.forecast.train import TrainError


def _features(tmp_path, **card):
    (tmp_path / "backbone.json").write_text(json.dumps({"grid": [8, 8], **card}))
    return tmp_path


def test_all_tokens_leave_the_model_params_as_they_are(tmp_path) -> None:
    assert token_selection({"d_model": 64}, _features(tmp_path)) == {"d_model": 64}


def test_maps_read_the_world_backbones_map_channels(tmp_path) -> None:
    got = token_selection({"tokens": "maps"}, _features(tmp_path, map_channels=[96, 109]))
    assert got == {"token_channels": [96, 109]}


def test_maps_without_part_maps_and_an_unknown_choice_are_one_line(tmp_path) -> None:
    with pytest.raises(TrainError, match="features have no part maps"):
        token_selection({"tokens": "maps"}, _features(tmp_path))
    with pytest.raises(TrainError, match=r"train.model.tokens='parts': valid: all, maps"):
        token_selection({"tokens": "parts"}, _features(tmp_path))


def test_a_pointer_is_given_the_token_grid(tmp_path) -> None:
    assert token_selection({"pointer": True}, _features(tmp_path))["token_grid"] == [8, 8]
