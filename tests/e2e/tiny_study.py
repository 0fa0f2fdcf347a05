"""The `tiny` study's helpers for the end-to-end tests: the CLI in a copy of the repository, and a
cheap copy of a built study for a test that runs more in it."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
IGNORE = shutil.ignore_patterns(".venv", ".git", "artifacts", "runs", "reports", ".palmcast",
                                "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis")
MODEL_VARIANTS = ("uncond", "goal", "uncond-30", "goal-30", "blind")


def palmcast(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([sys.executable, "-m", "palmcast.engine", "-C", str(root), *args],
                          capture_output=True, text=True, env=env, timeout=2400)  # a hang guard (loaded machines)


def run_json(root: Path, *args: str) -> dict:
    proc = palmcast(root, "run", "--profile", "tiny", "-j", "2", "--json", "-q", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def built(record: dict) -> set[str]:
    return {name for name, st in record["stages"].items() if st["action"] == "built"}


def _link_or_copy(src: str, dst: str) -> None:
    # A file without write bits is a published store file (make_read_only): the engine replaces
    # such files, never writes into them, so the copy may share its inode. Anything writable
    # (latest indexes, run records, the tree cache, locks) is copied.
    if os.stat(src).st_mode & stat.S_IWUSR:
        shutil.copy2(src, dst)
    else:
        os.link(src, dst)


def copy_study(src: Path, dst: Path) -> Path:
    """A copy of a built study at ``dst`` that a test may run in without touching ``src``."""
    shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    return dst
