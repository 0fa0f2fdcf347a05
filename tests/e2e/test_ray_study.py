"""End to end under Ray: the `tiny` study from an empty store with `--executor ray` (a local
Ray instance), giving the same keys and output digests as the local executor's study."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_smoke_study import IGNORE, REPO, built, palmcast, study  # noqa: F401 - study is a fixture

from palmcast.engine.store import Store

pytestmark = pytest.mark.slow


def test_tiny_study_under_ray_matches_the_local_study(tmp_path: Path, study: tuple[Path, dict]) -> None:  # noqa: F811
    local_root, local = study
    root = tmp_path / "ray-study"
    shutil.copytree(REPO, root, ignore=IGNORE)
    # the whole study in one command (the local study's helper allows 20 min; a loaded CI machine needs more)
    proc = subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "--profile", "tiny",
                           "--executor", "ray", "--json", "-q"], capture_output=True, text=True, timeout=2400,
                          env=dict(os.environ, PYTHONPATH=str(root), MUJOCO_GL="egl"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    rec = json.loads(proc.stdout)
    assert rec["status"] == "ok" and rec["executor"] == "ray"
    assert built(rec) == set(rec["stages"])  # an empty store: everything is built
    assert {n: s["key"] for n, s in rec["stages"].items()} == {n: s["key"] for n, s in local["stages"].items()}
    ours, theirs = Store(root), Store(local_root)
    for name, st in rec["stages"].items():
        assert ours.manifest(st["key"])["outputs"] == theirs.manifest(st["key"])["outputs"], name
    assert (root / "reports" / "tiny" / "report.md").read_bytes() == (local_root / "reports" / "tiny" / "report.md").read_bytes()
    check = palmcast(root, "verify")
    assert check.returncode == 0, check.stdout + check.stderr
