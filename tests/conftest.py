"""Suite-wide setup: headless MuJoCo, and the repository root importable (tests share fixtures)."""

import sys
from pathlib import Path

# Before anything imports mujoco: palmcast chooses headless EGL rendering (MUJOCO_GL).
import palmcast  # noqa: E402,F401  (sets MUJOCO_GL before mujoco is imported)

ROOT = str(Path(__file__).resolve().parents[1])
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
