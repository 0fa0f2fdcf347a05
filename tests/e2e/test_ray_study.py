"""End to end under Ray: the `tiny` study from an empty store with `--executor ray` (a local
Ray instance), against the local executor's study (the session's shared one, as its build left
it: tests/e2e/conftest.py): same keys, same output digests."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from palmcast.engine.store import Store
from tests.e2e.tiny_study import IGNORE, REPO, built, palmcast

# a hang guard, not a speed check: the study under Ray alone may take 40 min on a loaded machine
pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]
# Recordings carry rerun's wall-clock stamps (never byte-stable) and the report copies them into
# recordings/; the report's other files are compared file by file below. Every other stage is
# byte-identical: train, trials, evaluate and localisation pin their compute threads (a local
# worker starts with all cores, a Ray task with its reserved CPUs).
NOT_BYTE_STABLE = ("recordings",)


@pytest.fixture(scope="module")
def ray_study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("ray") / "ray-study"
    shutil.copytree(REPO, root, ignore=IGNORE)
    # the whole study in one command (the local study's helper allows 20 min; a loaded CI machine needs more)
    proc = subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "--profile", "tiny",
                           "--executor", "ray", "--json", "-q"], capture_output=True, text=True, timeout=2400,
                          env=dict(os.environ, PYTHONPATH=str(root), MUJOCO_GL="egl"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root, json.loads(proc.stdout)


def _files(outputs: dict) -> dict:
    """A manifest's outputs, file by file, the report's recordings/ copies left out."""
    return {out: {f: v for f, v in o.get("files", {}).items() if not f.startswith("recordings/")} or o.get("digest")
            for out, o in outputs.items()}


def differing(ray_study: tuple[Path, dict], study_snapshot: dict) -> list[str]:
    """Stages whose output files differ from the local study's."""
    (root, rec), theirs = ray_study, study_snapshot["outputs"]
    ours = Store(root)
    return [n for n, st in rec["stages"].items()
            if n.split("[")[0] not in NOT_BYTE_STABLE and _files(ours.manifest(st["key"])["outputs"]) != _files(theirs[st["key"]])]


# The shared study is asked for inside each test, not as an argument: pytest sets up a session
# fixture before a module one, so as an argument this worker would wait for the other worker to
# finish building it before starting the Ray build, instead of building beside it.


def test_tiny_study_under_ray_matches_the_local_study(ray_study: tuple[Path, dict], request: pytest.FixtureRequest) -> None:
    study_snapshot = request.getfixturevalue("study_snapshot")
    (root, rec), local = ray_study, study_snapshot["record"]
    assert rec["status"] == "ok" and rec["executor"] == "ray"
    assert built(rec) == set(rec["stages"])  # an empty store: everything is built
    assert {n: s["key"] for n, s in rec["stages"].items()} == {n: s["key"] for n, s in local["stages"].items()}
    assert Store(root).keys() == study_snapshot["keys"]  # shards included
    assert differing(ray_study, study_snapshot) == []  # evaluate[*], localisation and the report's figures included
    assert any(n.startswith("evaluate[") for n in rec["stages"]) and "localisation" in rec["stages"]
    assert (root / "reports" / "tiny" / "report.md").read_bytes().decode() == study_snapshot["report"]
    check = palmcast(root, "verify")
    assert check.returncode == 0, check.stdout + check.stderr
