"""scripts/start_probe.py on a small fake store: --row picks which labelled pose the probe locates."""

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np

_SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "start_probe.py"
_spec = importlib.util.spec_from_file_location("start_probe_script", _SCRIPT)
start_probe_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(start_probe_script)


def _fake_store(root: Path, n: int = 24) -> None:
    latest = root / "artifacts" / "latest" / "smoke"
    feats, labels = latest / "features" / "features", latest / "labels" / "labels"
    feats.mkdir(parents=True)
    labels.mkdir(parents=True)
    rng = np.random.default_rng(0)
    traj = np.zeros((n, 7, 8), np.float32)
    traj[:, :, :2] = rng.uniform(0.05, 0.95, (n, 1, 2))
    traj[:, 2:, :2] = 0.9  # from row 3 on, every clip is in the bottom-right cell (the "contact")
    ids = [f"c{i:02d}" for i in range(n)]
    with open(labels / "clips.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["clip_id", "split"])
        w.writerows([c, "train" if i < n - 8 else "validation"] for i, c in enumerate(ids))
    np.save(labels / "trajectories.npy", traj)
    np.save(labels / "valid.npy", np.ones((n, 7), bool))
    tokens = rng.standard_normal((n, 4, 3)).astype(np.float16)
    np.save(feats / "first.npy", tokens)
    np.save(feats / "goal.npy", tokens)
    with open(feats / "index.csv", "w", newline="") as f:
        csv.writer(f).writerows([["clip_id"], *[[c] for c in ids]])
    (feats / "backbone.json").write_text(json.dumps({"grid": [2, 2]}))


def test_row_selects_the_pose_and_out_of_range_rows_are_refused(tmp_path, capsys):
    _fake_store(tmp_path)
    assert start_probe_script.main(["--root", str(tmp_path), "--row", "3"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Cell of h_3 on a 2x2 grid; 16 training, 8 validation clips")
    prior = next(line for line in out.splitlines() if line.startswith("| position prior"))
    assert prior.split(" | ")[3] == "1.000"  # val top-1: h_3 is always in one cell, the prior alone finds it
    assert start_probe_script.main(["--root", str(tmp_path)]) == 0  # default: h_1, scattered
    prior = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| position prior"))
    assert float(prior.split(" | ")[3]) < 0.7
    assert start_probe_script.main(["--root", str(tmp_path), "--row", "9"]) == 2
    assert "--row 9: the labels have rows 1..7" in capsys.readouterr().err
