"""Ground-floor geometry: SO(3) maps and the palm-pose delta operators."""

from palmcast.geometry.deltas import (
    compose,
    delta,
    from_deltas,
    to_deltas,
)
from palmcast.geometry.so3 import (
    GeometryError,
    angle_deg,
    exp_so3,
    log_so3,
    project_to_so3,
)

__all__ = [
    "GeometryError",
    "angle_deg",
    "compose",
    "delta",
    "exp_so3",
    "from_deltas",
    "log_so3",
    "project_to_so3",
    "to_deltas",
]
