"""The `tiny` study, built once per session (shared by the xdist workers) and never changed after:
tests that run more in it get their own copy (`study_copy`); the Ray test compares against the
snapshot of its keys and output digests taken right after the build."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from filelock import FileLock

from palmcast.engine.store import Store
from tests.e2e.tiny_study import IGNORE, REPO, copy_study, run_json


def _snapshot(root: Path, record: dict) -> dict:
    store = Store(root)
    return {"record": record, "keys": store.keys(),
            "outputs": {k: store.manifest(k)["outputs"] for k in store.keys()},
            "report": (root / "reports" / "tiny" / "report.md").read_bytes().decode()}  # no newline translation


@pytest.fixture(scope="session")
def built_study(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Path, dict]:
    """A copy of the repository with the tiny study built once, and the snapshot taken then."""
    # xdist workers' base temps share a per-session parent; without xdist that parent holds
    # every earlier session's temps, so a study built there could be a stale one
    base = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    root, done = base / "e2e-study", base / "e2e-study.json"
    with FileLock(str(base / "e2e-study.lock")):
        if not done.is_file():
            if root.exists():
                shutil.rmtree(root)
            shutil.copytree(REPO, root, ignore=IGNORE)
            done.write_text(json.dumps(_snapshot(root, run_json(root))))
    return root, json.loads(done.read_text())


@pytest.fixture
def study(built_study: tuple[Path, dict]) -> tuple[Path, dict]:
    """The shared study's root and its first run's record (run nothing in it but a no-op)."""
    root, snap = built_study
    return root, snap["record"]


@pytest.fixture
def study_snapshot(built_study: tuple[Path, dict]) -> dict:
    """The shared study right after its build: record, store keys, output digests, report.md."""
    return built_study[1]


@pytest.fixture
def study_copy(built_study: tuple[Path, dict], tmp_path: Path) -> tuple[Path, dict]:
    """A private copy of the built study (store files hard-linked), for a test that builds more."""
    root, snap = built_study
    with FileLock(str(root) + ".rerun.lock"):  # never while a no-op rerun writes its record
        copy = copy_study(root, tmp_path / "e2e-study")
    return copy, snap["record"]
