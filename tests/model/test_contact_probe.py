"""palmcast.probes.contact: moved frames keep their labels, the localiser learns where the maps say,
and scripts/contact_probe.py runs on a small fake store."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from palmcast.probes import contact as cp

_SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "contact_probe.py"
_spec = importlib.util.spec_from_file_location("contact_probe_script", _SCRIPT)
contact_probe_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(contact_probe_script)


def _dot(h: int, w: int, xy) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    cv2.circle(img, (int(round(xy[0] * w)), int(round(xy[1] * h))), 2, (255, 255, 255), -1)
    return img


@pytest.mark.parametrize("seed", range(6))
def test_a_moved_frame_carries_its_label_along(seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.3, 0.7, 2)
    img = _dot(120, 200, xy)
    got = None
    while got is None:
        got = cp.move_frame(img, xy, rng)
    moved, label = got
    ys, xs = np.nonzero(moved[..., 0] > 200)  # the dot, not the grey border
    centre = np.array([xs.mean() + 0.5, ys.mean() + 0.5]) / (200, 120)
    assert np.abs(centre - label).max() < 0.02, (centre, label)
    assert ((0.05 < label) & (label < 0.95)).all()


def test_moved_copies_start_with_the_frame_and_drop_labels_that_leave():
    rng = np.random.default_rng(0)
    img = _dot(64, 64, (0.5, 0.5))
    imgs, labels = cp.moved_copies(img, np.array([0.5, 0.5]), rng, 5)
    assert len(imgs) == 6 and imgs[0] is img and np.allclose(labels[0], 0.5)
    # a label at the very edge leaves under almost every move: fewer copies, never a label outside
    imgs, labels = cp.moved_copies(_dot(64, 64, (0.02, 0.5)), np.array([0.02, 0.5]), rng, 5,
                                   cp.Moves(min_scale=1.0, max_scale=1.0, shift=0.01))
    assert len(imgs) == 1


def _maps(n: int, informative: bool, seed: int):
    """(n, 8, 6, 10) maps; when informative, channel 0 has a bump at the target's cell."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.1, 0.9, (n, 2))
    maps = rng.normal(0, 0.5, (n, 8, 6, 10))
    if informative:
        c = cp.cell_centres(6, 10).numpy()  # (60, 2)
        d2 = (((c[None] - xy[:, None]) * (10, 6)) ** 2).sum(-1)
        maps[:, 0] += 4 * np.exp(-d2 / 2).reshape(n, 6, 10)
    return torch.tensor(maps, dtype=torch.float32), torch.tensor(xy, dtype=torch.float32)


@pytest.mark.parametrize("head", cp.HEADS)
def test_the_localiser_finds_what_the_maps_show_and_nothing_when_they_show_nothing(head):
    xtr, ytr = _maps(400, True, 0)
    xva, yva = _maps(100, True, 1)
    model = cp.fit_localiser(xtr, ytr, head, epochs=40)
    const = cp.scores(np.repeat(ytr.mean(0)[None].numpy(), 100, 0), yva)["mean"]
    assert cp.scores(cp.locate(model, xva), yva)["mean"] < 0.3 * const
    blind = cp.fit_localiser(*_maps(400, False, 0), head, epochs=40)
    nx, ny = _maps(100, False, 1)
    assert cp.scores(cp.locate(blind, nx), ny)["mean"] > 0.8 * const


def test_errors_and_scores():
    with pytest.raises(cp.ProbeError, match="valid: linear, conv"):
        cp.HeatmapLocaliser(4, "mlp")
    with pytest.raises(cp.ProbeError, match="same, non-zero number"):
        cp.fit_localiser(torch.zeros(3, 4, 2, 2), torch.zeros(2, 2))
    s = cp.scores(np.array([[0.0, 0.0], [0.03, 0.0], [0.0, 0.1]]), np.zeros((3, 2)))
    assert s == {"mean": pytest.approx(0.13 / 3), "within": pytest.approx(1 / 3), "within2": pytest.approx(2 / 3), "n": 3}


def _fake_store(root: Path, n: int = 16) -> None:
    """Clips whose first frame shows a white square where h_3 lies; a fixed-seed MobileNetV2 backbone."""
    latest = root / "artifacts" / "latest" / "smoke"
    clips, labels, feats = latest / "clip" / "clips", latest / "labels" / "labels", latest / "features" / "features"
    for d in (labels, feats):
        d.mkdir(parents=True)
    rng = np.random.default_rng(0)
    traj = np.zeros((n, 7, 8), np.float32)
    traj[:, :, :2] = rng.uniform(0.3, 0.7, (n, 1, 2))
    rows = []
    for i in range(n):
        (clips / "frames" / f"c{i}").mkdir(parents=True)
        img = np.full((64, 112, 3), 40, np.uint8)
        x, y = (traj[i, 2, :2] * (112, 64)).astype(int)
        img[y - 4 : y + 4, x - 4 : x + 4] = 255
        cv2.imwrite(str(clips / "frames" / f"c{i}" / "0.png"), img)
        rows.append({"clip_id": f"c{i}", "frames": ";".join([f"frames/c{i}/0.png"] * 7),
                     "split": "train" if i < n - 4 else "validation"})
    for path, fields in ((clips / "index.csv", ["clip_id", "frames"]), (labels / "clips.csv", ["clip_id", "split"])):
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fields, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
    np.save(labels / "trajectories.npy", traj)
    np.save(labels / "valid.npy", np.ones((n, 7), bool))
    (feats / "backbone.json").write_text(json.dumps(
        {"config": {"arch": "mobilenet_v2", "weights": "none", "input_size": [64, 112]}}))


def test_script_prints_the_table_and_refuses_bad_rows(tmp_path, capsys):
    _fake_store(tmp_path)
    args = ["--root", str(tmp_path), "--copies", "2", "--epochs", "2", "--robot-trials", "0"]
    assert contact_probe_script.main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("Locating h_3 with a linear heatmap on the stride-16 map; 36 training images")
    assert "| localiser | " in out and "| constant (training mean) | " in out
    assert contact_probe_script.main([*args, "--finetune", "--head", "conv"]) == 0
    assert "with its last blocks fine-tuned" in capsys.readouterr().out
    assert contact_probe_script.main([*args, "--row", "8"]) == 2
    assert "--row 8: the labels have rows 1..7" in capsys.readouterr().err
    assert contact_probe_script.main(["--root", str(tmp_path / "nowhere")]) == 2
    assert "missing; run `palmcast run" in capsys.readouterr().err


def test_robot_views_pair_each_initial_render_with_the_oracle_contact():
    # what the script scores on: the trials' own seeds
    from palmcast.trials.views import contact_views

    views = list(contact_views(1, 0, {"width": 320, "height": 240}))
    images, contacts = [rgb for _, _, rgb, _ in views], np.array([h[0, :2] for _, _, _, h in views])
    assert len(images) == len(contacts) == 11  # Tables 1 and 2, one scene per cell
    assert images[0].shape == (240, 320, 3) and images[0].dtype == np.uint8
    assert ((0 < contacts) & (contacts < 1)).all()
