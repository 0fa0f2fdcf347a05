"""What every object shares: placement, joint dynamics, surface finish, the build record, the state.

Also the object library's errors (``WorldError`` is the root of ``palmcast.world``'s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from palmcast.errors import PalmcastError

RGBA = tuple[float, float, float, float]


class WorldError(PalmcastError):
    """Root of the errors raised by ``palmcast.world``."""


class ObjectError(WorldError, ValueError):
    """An object kind, parameter, state or name given to the object library is invalid."""


@dataclass(frozen=True)
class Placement:
    """Where an object stands: footprint centre ``(x, y, z)`` (m, world) and ``yaw`` (rad) about +z."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0

    def quat(self) -> tuple[float, float, float, float]:
        """The yaw as a MuJoCo quaternion ``(w, x, y, z)``."""
        return (float(np.cos(self.yaw / 2)), 0.0, 0.0, float(np.sin(self.yaw / 2)))

    def to_world(self, local: np.ndarray) -> np.ndarray:
        """Map object-frame points ``(..., 3)`` to world coordinates."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return np.asarray(local, float) @ rot.T + np.array([self.x, self.y, self.z])


@dataclass(frozen=True)
class JointDynamics:
    """Passive dynamics of an articulation (keeps parts where they are left)."""

    damping: float = 2.0
    frictionloss: float = 0.3
    armature: float = 0.01
    stiffness: float = 0.0  # spring towards the closed state (N/m or N·m/rad)


@dataclass(frozen=True)
class Finish:
    """How a part looks: its colour ``rgba`` and, optionally, a named material of the spec."""

    rgba: RGBA
    material: str | None = None

    def __post_init__(self) -> None:
        if len(self.rgba) != 4:
            raise ObjectError(f"Finish.rgba: {self.rgba!r} must be 4 numbers (r, g, b, a)")


@dataclass(frozen=True)
class ObjectInfo:
    """What :func:`build_object` created, by role.

    - ``joints``: role -> joint name (``top``/``bottom``; ``hinge``; ``free``; ``piece<i>``).
    - ``bodies``: role -> body name (``base`` for the static carcass/board, moving parts by role).
    - ``sites``: role -> site name (see the package docstring).
    - ``joint_axes``: role -> joint axis in the object frame (articulations only).
    - ``joint_ranges``: role -> ``(closed, open)`` limits (articulations only).
    - ``free_bodies``: roles of bodies with a free joint (bowl, pieces), in order.
    - ``initial_state``: the joint values asked for at build time (role -> value).
    - ``params``: the parameter dataclass used.
    """

    kind: str
    name: str
    placement: Placement
    joints: dict[str, str]
    bodies: dict[str, str]
    sites: dict[str, str]
    geoms: tuple[str, ...]
    joint_axes: dict[str, tuple[float, float, float]]
    joint_ranges: dict[str, tuple[float, float]]
    free_bodies: tuple[str, ...]
    initial_state: dict[str, float]
    params: Any

    @property
    def articulations(self) -> tuple[str, ...]:
        """Roles of the limited slide/hinge joints (those with a closed/open range)."""
        return tuple(self.joint_ranges)


@dataclass(frozen=True)
class ObjectState:
    """One object's state: ``joints`` role -> value (m or rad); ``poses`` role -> (7,) world pose."""

    kind: str
    name: str
    joints: dict[str, float]
    poses: dict[str, np.ndarray]

    def as_vector(self) -> np.ndarray:
        """All values in a fixed order (joints by role, then poses by role), float64 (D,)."""
        parts = [np.array([self.joints[k] for k in sorted(self.joints)], float)]
        parts += [np.asarray(self.poses[k], float) for k in sorted(self.poses)]
        return np.concatenate(parts) if parts else np.zeros(0)


def tilt_angle(pose: np.ndarray) -> float:
    """Angle (rad) between a free body's local +z and world +z, from a (7,) pose ``(x, y, z, qw, qx, qy, qz)``."""
    _, qx, qy, _ = (float(v) for v in pose[3:7])
    # z-component of the rotated unit z: 1 − 2(qx² + qy²)
    return float(np.arccos(np.clip(1.0 - 2.0 * (qx * qx + qy * qy), -1.0, 1.0)))


def check_positive(obj: Any, names: tuple[str, ...]) -> None:
    """Every field ``names`` of ``obj`` must be > 0."""
    for n in names:
        v = getattr(obj, n)
        if not v > 0:
            raise ObjectError(f"{type(obj).__name__}.{n}={v} must be > 0")
