"""palmcast: cast palm trajectories from one image.

Two rooms that never import each other: `palmcast.engine` (a generic, cached
experiment engine) and the study library (everything else). Only `stages/`
meets both.
"""

import os

# The one place MUJOCO_GL is chosen: headless EGL unless the user set another backend.
# MuJoCo reads it on import, and every study module that imports mujoco imports this package first.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
