"""Suite-wide setup: headless MuJoCo, and the repository root importable (tests share fixtures)."""

import os
import sys
from pathlib import Path

# Before anything imports mujoco: render through EGL (Mesa), never a window.
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = str(Path(__file__).resolve().parents[1])
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
