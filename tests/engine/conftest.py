"""Fixtures: a small study-shaped project, built once and copied for each test."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from base_project import write_base
from engine_helpers import run


@pytest.fixture(scope="session")
def built_base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("base") / "proj"
    root.mkdir()
    write_base(root)
    rec = run(root, "-j", "2")
    assert rec["_code"] == 0, rec["_err"]
    (root / "counts.log").unlink()
    return root


@pytest.fixture
def proj(built_base: Path, tmp_path: Path) -> Path:
    """A copy of the built base project (artifacts included), fresh for each test."""
    root = tmp_path / "proj"
    shutil.copytree(built_base, root, symlinks=True)
    return root
