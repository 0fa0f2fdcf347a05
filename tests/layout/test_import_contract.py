"""The three-room rule and the study's layers, as import-linter contracts (pyproject.toml).

The engine imports no study module and none of torch, mujoco, cv2; the study imports
neither the engine nor a stage; no study module imports one of a room above its own.
The contracts must hold on the repository, and a planted violation must break them.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT = Path(sys.executable).parent / "lint-imports"


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}  # the copy's palmcast wins over any installed one
    return subprocess.run([str(LINT), "--no-cache", "--no-logo", "--config", str(root / "pyproject.toml")],
                          cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_the_repository_keeps_every_contract():
    run = _lint(ROOT)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "3 kept, 0 broken" in run.stdout, run.stdout


@pytest.mark.parametrize(("module", "line", "broken"), [
    ("palmcast/geometry/deltas.py", "from palmcast.engine import StageContext",
     "The study imports neither the engine nor a stage"),
    ("palmcast/world/success.py", "import palmcast.trials.design",
     "The study's rooms are layered"),
    ("palmcast/engine/hashing.py", "import torch",
     "The engine imports no study module"),
    ("palmcast/engine/keys.py", "from palmcast.tasks import TASKS",
     "The engine imports no study module"),
])
def test_a_planted_violation_breaks_its_contract(tmp_path, module, line, broken):
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("palmcast", "stages"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path).returncode == 0  # the copy keeps them, as the repository does
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n{line}  # planted\n")
    run = _lint(tmp_path)
    assert run.returncode == 1, run.stdout + run.stderr
    assert f"{broken}" in run.stdout and "BROKEN" in run.stdout, run.stdout
    assert "1 broken" in run.stdout, run.stdout


def test_no_script_or_benchmark_imports_a_stage():
    # stages are glue the engine calls; command lines call the library (probes/, trials/, ...)
    offenders = []
    for path in sorted([*(ROOT / "scripts").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")]):
        for n, text in enumerate(path.read_text().splitlines(), 1):
            stripped = text.strip()
            if stripped.startswith(("import stages", "from stages")) or "stages/" in stripped and "sys.path" in stripped:
                offenders.append(f"{path.name}:{n}: {stripped}")
    assert offenders == [], offenders
