"""features -> train -> evaluate stages on a tiny clips/labels fixture, via hand-built StageContexts."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from palmcast.engine import Shard, StageContext
from palmcast.features import FeaturesError
from palmcast.forecast.checkpoint import load_checkpoint
from stages import evaluate as evaluate_stage
from stages import features as features_stage
from stages import train as train_stage


def _ctx(tmp: Path, name: str, params: dict, inputs: dict, output: str, **kw) -> StageContext:
    (tmp / f"{name}.work").mkdir(exist_ok=True)
    return StageContext(name=name, params=params, inputs=inputs, outputs={output: tmp / name},
                        workdir=tmp / f"{name}.work", show_progress=False, **kw)


def make_study(root: Path, n: int, n_val: int) -> tuple[Path, Path]:
    """``n`` clips whose first frame shows a red square where the palm starts; motion depends on
    its row; the last ``n_val`` are validation clips. Hand-free first frames under truth/."""
    clips, labels = root / "clips", root / "labels"
    labels.mkdir(parents=True)
    rng = np.random.default_rng(0)
    rows, trajs = [], []
    for i in range(n):
        cid = f"P01_01_{i:03d}"
        x, y = rng.uniform(0.2, 0.8, 2)
        d = clips / "frames" / cid
        d.mkdir(parents=True)
        for k in range(7):
            img = np.full((64, 64, 3), 200, np.uint8)
            cv2.rectangle(img, (int(x * 64) - 5, int(y * 64) - 5), (int(x * 64) + 5, int(y * 64) + 5), (0, 0, 255), -1)
            cv2.imwrite(str(d / f"{k}.png"), img)
        t = np.zeros((7, 8), np.float32)
        t[:, 0] = x + np.linspace(0, 0.1 if y < 0.5 else -0.1, 7)
        t[:, 1], t[:, 2] = y, 0.3
        trajs.append(t)
        free = root / "truth" / "P01_01" / "frames"
        free.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(free / f"{i:03d}_first.png"), np.full((64, 64, 3), 200, np.uint8))  # no hand, no square
        rows.append({"clip_id": cid, "narration_id": f"P01_01_{i}", "video_id": "P01_01",
                     "split": "train" if i < n - n_val else "validation", "narration": "open cupboard door",
                     "verb": "open", "noun": "cupboard", "frames": ";".join(f"frames/{cid}/{k}.png" for k in range(7))})
    for path, fields in ((clips / "index.csv", ["clip_id", "split", "frames"]),
                         (labels / "clips.csv", ["clip_id", "narration_id", "video_id", "split", "narration", "verb", "noun"])):
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    np.save(labels / "trajectories.npy", np.stack(trajs))
    np.save(labels / "valid.npy", np.ones((n, 7), bool))
    return clips, labels


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory) -> tuple[Path, Path]:
    """40 clips (10 for validation): see make_study."""
    return make_study(tmp_path_factory.mktemp("study"), 40, 10)


FEAT_PARAMS = {"arch": "resnet18", "weights": "none", "input_size": [64, 64], "batch_size": 8, "shards": 2}


def _sharded_features(tmp: Path, params: dict, inputs: dict) -> StageContext:
    """Run the features stage as 2 shards (under tmp/s0, tmp/s1) and merge them into tmp/m."""
    shards = []
    for i in range(2):
        sub = tmp / f"s{i}"
        sub.mkdir()
        features_stage.run(_ctx(sub, "features", params, inputs, "features", shard=Shard(i, 2)))
        shards.append({"features": sub / "features"})
    (tmp / "m").mkdir()
    merged = _ctx(tmp / "m", "features", params, inputs, "features", shard_outputs=shards)
    features_stage.merge(merged)
    return merged


def test_features_stage_and_shards_merge_byte_identical(tmp_path, tiny_study):
    clips, labels = tiny_study
    ins = {"clips": clips, "labels": labels}
    ctx = _ctx(tmp_path, "features", FEAT_PARAMS, ins, "features")
    features_stage.run(ctx)
    out = tmp_path / "features"
    first = np.load(out / "first.npy")
    assert first.shape == (40, 4, 512) and first.dtype == np.float16
    bj = json.loads((out / "backbone.json").read_text())
    assert bj["pretrained"] is False and "NOT pretrained" in bj["note"]
    _sharded_features(tmp_path, FEAT_PARAMS, ins)
    merged = tmp_path / "m"
    for f in ("first.npy", "goal.npy", "index.csv", "backbone.json"):
        assert (merged / "features" / f).read_bytes() == (out / f).read_bytes(), f
    assert bj["grid"] == [2, 2] and bj["num_tokens"] == 4


def test_sharded_goal_alignment_counts_add_up_in_merge(tmp_path, tiny_study):
    """merge reassembles the per-clip goal_aligned flags in labels' order and counts every clip."""
    clips, labels = tiny_study
    ins = {"clips": clips, "labels": labels}
    params = {**FEAT_PARAMS, "align_goal": True}
    whole = _ctx(tmp_path, "features", params, ins, "features")
    features_stage.run(whole)
    flags = np.load(tmp_path / "features" / "goal_aligned.npy")
    assert flags.shape == (40,) and flags.dtype == bool
    merged = _sharded_features(tmp_path, params, ins)
    assert (tmp_path / "m" / "features" / "goal_aligned.npy").read_bytes() == (tmp_path / "features" / "goal_aligned.npy").read_bytes()
    assert merged.metrics["goals_aligned"] == whole.metrics["goals_aligned"] == int(flags.sum())
    assert merged.metrics["goals_aligned"] + merged.metrics["goals_unaligned"] == 40


def test_features_stage_removes_hands_from_the_boxes_in_labels(tmp_path, tiny_study):
    """With remove_hands, a clip whose 'hand' (the red square) is boxed encodes like a hand-free frame."""
    clips, labels = tiny_study
    lab = tmp_path / "labels"
    lab.mkdir()
    for f in ("clips.csv", "trajectories.npy", "valid.npy"):
        (lab / f).write_bytes((labels / f).read_bytes())
    traj = np.load(labels / "trajectories.npy")
    boxes = np.full((40, 7, 2, 8), np.nan, np.float32)
    boxes[:, :, 0, 0:2] = traj[:, :1, :2] - 7 / 64  # the square's box, around (x, y) at t = 0
    boxes[:, :, 0, 2:4] = 14 / 64
    params = {**FEAT_PARAMS, "shards": 1, "remove_hands": True, "hand_pad": 0.1}
    with pytest.raises(FeaturesError, match="hand_boxes.npy: missing"):
        features_stage.run(_ctx(tmp_path, "f0", params, {"clips": clips, "labels": lab}, "features"))
    np.save(lab / "hand_boxes.npy", boxes)
    features_stage.run(_ctx(tmp_path, "f1", params, {"clips": clips, "labels": lab}, "features"))
    features_stage.run(_ctx(tmp_path, "f2", FEAT_PARAMS, {"clips": clips, "labels": lab}, "features"))
    removed, kept = np.load(tmp_path / "f1" / "first.npy"), np.load(tmp_path / "f2" / "first.npy")
    spread = lambda a: float(np.abs(a.astype(np.float32) - a.astype(np.float32).mean(0)).mean())  # noqa: E731
    assert spread(removed) < 0.2 * spread(kept)  # the square no longer tells the clips apart
    ctx = _ctx(tmp_path, "f4", {**params, "align_goal": True}, {"clips": clips, "labels": lab}, "features")
    features_stage.run(ctx)  # the goal frames go through the ego-motion chain; each clip is counted
    assert ctx.metrics["goals_aligned"] + ctx.metrics["goals_unaligned"] == 40
    np.save(lab / "hand_boxes.npy", boxes[:, :3])
    with pytest.raises(FeaturesError, match="expected \\(40, 7, 2, 8\\)"):
        features_stage.run(_ctx(tmp_path, "f3", params, {"clips": clips, "labels": lab}, "features"))


def test_train_and_evaluate_stages(tmp_path, tiny_study):
    clips, labels = tiny_study
    features_stage.run(_ctx(tmp_path, "features", FEAT_PARAMS, {"clips": clips, "labels": labels}, "features"))
    params = {"goal": True, "fraction": 1.0,
              "model": {"d_model": 32, "n_heads": 4, "n_enc_layers": 1, "n_dec_layers": 1, "latent_dim": 4,
                        "cvae_hidden": 32},
              "train": {"epochs": 2, "batch_size": 16}}
    ins = {"features": tmp_path / "features", "labels": labels}
    ctx = _ctx(tmp_path, "model", params, ins, "model", variant="goal")
    train_stage.run(ctx)
    m = tmp_path / "model"
    assert {p.name for p in m.iterdir()} >= {"checkpoint.pt", "config.json", "loss.csv", "loss.png"}
    assert torch.load(m / "checkpoint.pt", weights_only=True)["config"]["goal"] is True
    assert load_checkpoint(m / "checkpoint.pt").cfg.num_tokens == 4
    assert len((m / "loss.csv").read_text().splitlines()) == 3 and ctx.metrics["train_clips"] == 30
    if not torch.cuda.is_available():  # device: auto (the default) is the CPU here, and the manifest says so
        assert ctx.metrics["device"] == "cpu" and ctx.metrics["torch_version"] == torch.__version__
    truth = clips.parent / "truth"
    ev_ctx = _ctx(tmp_path, "metrics", {"num_samples": 5, "seed": 0}, {**ins, "model": m, "truth": truth}, "metrics",
                  variant="goal")
    evaluate_stage.run(ev_ctx)
    rec = json.loads((tmp_path / "metrics" / "metrics.json").read_text())
    assert ev_ctx.metrics["torch_version"] == torch.__version__ and "cuda_version" in ev_ctx.metrics
    assert set(rec["methods"]) == {"model", "zero_motion", "random_train", "nearest_neighbours", "noise"}
    assert rec["methods"]["model"]["overall"]["clips"] == 10
    assert "open_door" in rec["methods"]["model"]["per_task"]
    assert "| model |" in (tmp_path / "metrics" / "metrics.md").read_text()
    hf = rec["hand_free_start"]
    assert hf["clips"] == 10 and set(hf) == {"clips", "hand_free", "with_hand"}
    assert "hand-free" in (tmp_path / "metrics" / "metrics.md").read_text()
    ab = rec["goal_ablation"]  # a goal model: sampled with other clips' goals, on validation and its 30 training clips
    assert set(ab) == {"validation", "training"}
    assert ab["validation"]["own_goal"] == rec["methods"]["model"]["overall"]
    assert ab["training"]["own_goal"]["clips"] == 30
    assert "another clip's" in (tmp_path / "metrics" / "metrics.md").read_text()
    bare = tmp_path / "bare_model"  # a checkpoint without train's config.json: one clear error
    bare.mkdir()
    (bare / "checkpoint.pt").write_bytes((m / "checkpoint.pt").read_bytes())
    with pytest.raises(ValueError, match="config.json: cannot read train.fraction and train.subset_seed"):
        evaluate_stage.run(_ctx(tmp_path, "metrics2", {"num_samples": 5, "seed": 0}, {**ins, "model": bare},
                                "metrics", variant="goal"))
    with pytest.raises(ValueError, match="unknown params"):
        train_stage.run(_ctx(tmp_path, "model2", {**params, "lr": 1}, ins, "model"))


def test_world_features_shards_merge_byte_identical_and_carry_the_checkpoint(tmp_path, tiny_study):
    from palmcast.features.world_net import WorldNet
    from palmcast.pretrain.fit import save

    clips, labels = tiny_study
    save(WorldNet(), tmp_path / "pretrain" / "backbone.pt")
    ins = {"clips": clips, "labels": labels, "backbone": tmp_path / "pretrain"}
    params = {"backbone": "world", "input_size": [64, 64], "batch_size": 8, "shards": 2}
    features_stage.run(_ctx(tmp_path, "features", params, ins, "features"))
    _sharded_features(tmp_path, params, ins)
    whole, merged = tmp_path / "features", tmp_path / "m" / "features"
    for f in ("first.npy", "goal.npy", "index.csv", "backbone.json", "backbone.pt"):
        assert (merged / f).read_bytes() == (whole / f).read_bytes(), f
    bj = json.loads((merged / "backbone.json").read_text())
    assert bj["config"]["arch"] == "world_mobilenet_v2" and bj["map_channels"] == [96, 109]
