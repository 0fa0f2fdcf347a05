"""The world backbone: pretraining is deterministic, its checkpoint loads weights-only beside backbone.json,
and its token grid is at least 8 x 8 at the study's input size."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from palmcast.features import FeaturesError, encode_images, load_backbone
from palmcast.features.clip_tokens import WORLD_CHECKPOINT, backbone_config
from palmcast.features.world_net import NUM_KINDS, NUM_PARTS, TRUNK_CHANNELS, WorldNet
from palmcast.pretrain.fit import PretrainError, PretrainParams, iou, pretrain, save, split_scenes
from palmcast.pretrain.labels import IGNORE


def _corpus(n: int = 16) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n, 64, 96, 3), dtype=np.uint8)
    parts = np.zeros((n, 64, 96), np.uint8)
    parts[:, 16:40, 24:64] = 4
    images[:, 16:40, 24:64] = (200, 30, 30)  # a red "body" the model can learn
    parts[:, :4] = IGNORE
    return {"images": images, "kinds": parts.copy(), "parts": parts, "depth": np.ones((n, 64, 96), np.float16)}, \
        np.repeat(np.arange(n // 2), 2)


def test_pretraining_is_seeded_and_learns_the_labels(tmp_path: Path) -> None:
    corpus, scenes = _corpus()
    p = PretrainParams(init="imagenet", epochs=12, batch_size=4, lr=0.005, holdout=0.25, threads=1)
    a, ma = pretrain(corpus, scenes, p)
    b, mb = pretrain(corpus, scenes, p)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
    assert ma == mb
    assert ma["heldout"]["part_iou"]["body"] > 0.5  # the red block is found on held-out scenes
    save(a, tmp_path / "backbone.pt")
    sd = torch.load(tmp_path / "backbone.pt", weights_only=True)
    assert set(sd) == set(WorldNet().state_dict())


def test_held_out_scenes_are_whole_scenes() -> None:
    train, held = split_scenes(np.array([0, 0, 1, 1, 2, 2, 3, 3]), 0.25)
    assert set(train) == set(range(6)) and set(held) == {6, 7}
    with pytest.raises(PretrainError, match="pretrain.freeze"):
        PretrainParams(freeze=9)


def test_iou_counts_only_labelled_pixels() -> None:
    truth = np.array([[1, 1, IGNORE], [0, 0, 0]])
    pred = np.array([[1, 0, 1], [0, 0, 1]])
    assert iou(pred, truth, 2) == [round(2 / 4, 4), round(1 / 3, 4)]  # the ignored pixel counts nowhere


def test_world_features_load_from_their_own_folder(tmp_path: Path) -> None:
    ckpt = tmp_path / "pretrain"
    save(WorldNet(), ckpt / "backbone.pt")
    out = tmp_path / "features"
    cfg = backbone_config({"backbone": "world", "input_size": [160, 224], "arch": "mobilenet_v2",
                           "weights": "packaged", "shards": 2}, ckpt, out)
    bb = load_backbone(cfg)
    assert bb.token_grid() == [10, 14]  # >= 8 x 8 at the study's input size
    (out / "backbone.json").write_text(json.dumps(bb.describe(140)))
    moved = tmp_path / "elsewhere"
    out.rename(moved)  # a store moves artifacts: the checkpoint is found beside backbone.json
    record = json.loads((moved / "backbone.json").read_text())
    assert record["config"]["weights"] == WORLD_CHECKPOINT
    tokens = encode_images(load_backbone(moved / "backbone.json"), [np.zeros((240, 320, 3), np.uint8)])
    assert tokens.shape == (1, 140, TRUNK_CHANNELS + NUM_PARTS + NUM_KINDS)
    maps = tokens[0, :, TRUNK_CHANNELS : TRUNK_CHANNELS + NUM_PARTS].astype(np.float32)
    assert np.allclose(maps.sum(1), 1.0, atol=1e-2)  # pooled part probabilities


def test_world_backbone_needs_its_checkpoint(tmp_path: Path) -> None:
    with pytest.raises(FeaturesError, match="needs the input 'backbone'"):
        backbone_config({"backbone": "world"}, None, tmp_path)
    with pytest.raises(FeaturesError, match="must be null"):
        backbone_config({"backbone": "imagenet"}, tmp_path, tmp_path)
    with pytest.raises(FeaturesError, match="backbone.pt: missing"):
        backbone_config({"backbone": "world"}, tmp_path, tmp_path / "out")
