"""Fault injection: the disk full at 40 points of a small pipeline's life (see diskfull_driver.py).

Needs a private mount namespace for a size-limited tmpfs (``unshare --user --map-root-user
--mount``); skipped where the kernel or the sandbox forbids it.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from engine_helpers import env

DRIVER = Path(__file__).with_name("diskfull_driver.py")
UNSHARE = ["unshare", "--user", "--map-root-user", "--mount"]


def _can_mount(tmp: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    d = tmp / "probe-mnt"
    d.mkdir()
    p = subprocess.run([*UNSHARE, "mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)], capture_output=True)
    return p.returncode == 0


@pytest.mark.slow
def test_disk_full_at_many_points_is_one_line_and_never_corrupts(tmp_path):
    if not _can_mount(tmp_path):
        pytest.skip("no private mount namespace here (unshare --mount not permitted)")
    p = subprocess.run([*UNSHARE, sys.executable, str(DRIVER), str(tmp_path / "work"), "40"],
                       capture_output=True, text=True, env=env(), timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    assert result["tried"] >= 30
    assert result["passed"] == result["tried"], "\n\n".join(result["failures"])
