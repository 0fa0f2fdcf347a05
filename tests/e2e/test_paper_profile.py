"""End to end: the `paper` profile itself (not `smoke` with its paths swapped) on a small download in
the real layouts (tests/e2e/paper_download.py), through the real CLI in a copy of the repository:
clip -> (FrankMocap on the listed frames) -> labels -> features -> train -> evaluate, sizes reduced
with --set only."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.e2e.paper_download import VIDEOS, write_epic, write_frankmocap
from tests.fixtures_epic import malicious_pickle

REPO = Path(__file__).resolve().parents[2]
IGNORE = shutil.ignore_patterns(".venv", ".git", "artifacts", "runs", "reports", ".palmcast", "__pycache__",
                                ".pytest_cache", ".ruff_cache", ".hypothesis", "epic", "epic-*", "frankmocap")
# the paper profile's code and parameters, with the sizes a CI machine affords
SETS = ["clip.image_size=[160, 96]", "features.input_size=[64, 64]", "train.model.d_model=32",
        "train.model.n_heads=2", "train.model.n_enc_layers=1", "train.model.n_dec_layers=1",
        "train.model.latent_dim=8", "train.model.cvae_hidden=32", "train.train.epochs=2",
        "train.train.batch_size=4", "evaluate.num_samples=2", "evaluate.figures=1",
        "robot_views.views_per_cell=1"]

pytestmark = pytest.mark.slow


def palmcast(root: Path, *args: str) -> subprocess.CompletedProcess:
    sets = [a for s in SETS for a in ("--set", s)]
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), *args, "--profile", "paper",
                           *sets], capture_output=True, text=True, env=env, timeout=1200)


def output(root: Path, stage: str) -> Path:
    proc = palmcast(root, "show", stage, "--path")
    assert proc.returncode == 0, proc.stderr
    return Path(proc.stdout.strip())


def test_paper_profile_on_a_real_format_download(tmp_path: Path) -> None:
    root = tmp_path / "repo"
    shutil.copytree(REPO, root, ignore=IGNORE)
    write_epic(root / "data")

    # 1. clip: 59.94 and 50 fps videos and an rgb_frames-only participant, every segment counted
    proc = palmcast(root, "run", "clip", "-q")
    assert proc.returncode == 0, proc.stderr
    clips = output(root, "clip") / "clips"
    summary = json.loads((clips / "summary.json").read_text())
    assert summary["segments"] == {"read": 12, "not_in_splits": 2, "filtered_verb": 1, "filtered_noun": 1,
                                   "selected": 10, "empty_narration_timestamp": 1}
    assert summary["clips"] == 9 and summary["rejections"] == {"missing_video": 1}
    assert summary["sources"] == {"rgb_frames": 3, "videos": 6}  # source: [videos, rgb_frames]
    assert {p.stem for p in (clips / "hand_frames").glob("*.txt")} == set(VIDEOS)

    # 2. "FrankMocap" on exactly the listed frames, written as upstream writes its pickles
    hands = write_frankmocap(root / "data", clips / "hand_frames")
    assert hands == summary["hand_frames"]

    # 3. a malicious pickle at a sampled frame: one line naming the file and the global, nothing published
    good = root / "data" / "frankmocap" / "P01_01" / "mocap" / "00009_prediction_result.pkl"  # EPIC frame 10
    saved = good.read_bytes()
    good.write_bytes(malicious_pickle(tmp_path / "pwned"))
    proc = palmcast(root, "run", "labels", "-q")
    assert proc.returncode == 1 and not (tmp_path / "pwned").exists()
    failure = [ln for ln in proc.stderr.splitlines() if not ln.startswith("palmcast: note:")]  # (the CPU-only note)
    assert len(failure) == 1, proc.stderr  # exactly one line
    assert "00009_prediction_result.pkl: refuses to load global posix.system" in proc.stderr
    assert "stale" in palmcast(root, "status", "labels").stdout
    good.write_bytes(saved)

    # 4. labels -> features -> train -> evaluate for one model variant
    proc = palmcast(root, "run", "evaluate[goal]", "--json", "-q")
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = json.loads(proc.stdout)
    actions = {n: s["action"] for n, s in record["stages"].items()}
    assert actions == {"clip": "reused", "labels": "built", "features": "built", "train[goal]": "built",
                       "robot_views": "built", "evaluate[goal]": "built"}  # the robot world is simulated in every profile
    quality = json.loads((output(root, "labels") / "labels" / "quality.json").read_text())
    assert quality["clips_in"] == 9 and quality["clips_kept"] >= 8
    assert quality["naming"] == {"epic": 2, "video": 1} and quality["missing_pickles"] == 0
    metrics = output(root, "evaluate[goal]") / "metrics"
    assert any(metrics.rglob("*.json"))
    assert "up to date  evaluate[goal]" in palmcast(root, "status", "evaluate[goal]").stdout
