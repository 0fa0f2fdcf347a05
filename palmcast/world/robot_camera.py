"""The robot world's fixed camera: its nominal pose and randomisation range, as data.

The paper's workspace (its Fig. "Robot workspace"): "a white table with a camera
in one of the corners, and the robot base on its opposite edge". We express
camera poses in the **workspace frame**:

- origin at the workspace centre, on the table top;
- ``+x`` pointing away from the robot base (the robot stands at ``-x``);
- ``+z`` up (normal to the table top), ``+y = z × x``.

In the robot world (``palmcast.world.robot``) the robot base is the world origin,
the table top is at the base's height (``z = 0``) and the workspace centre is at
``WORKSPACE_CENTRE_BASE`` in the base frame, axes aligned.

A camera pose is the camera centre ``c`` and a look-at point ``p``; it falls in
the robot camera's range when

- its distance ``‖c − centre‖`` is in ``DISTANCE_RANGE`` (0.8–1.4 m),
- its height ``c_z`` above the table is in ``HEIGHT_RANGE`` (0.4–0.9 m),
- its azimuth ``atan2(c_y, c_x)`` is in ``±AZIMUTH_RANGE`` (a corner on the far
  side of the table, either left or right), and
- its optical axis points at the workspace: the angle between the axis and
  ``centre − c`` is at most ``MAX_AXIS_OFFSET``.

The smoke world's engineer uses :func:`pose_in_range` to keep its human
third-person views out of this range (the robot's viewpoint must be unseen in
training, as in the paper). The robot world samples inside the narrower
``SAMPLE_*`` ranges, so a sampled pose is always in range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from palmcast.errors import PalmcastError

__all__ = [
    "AZIMUTH_RANGE",
    "DISTANCE_RANGE",
    "FOVY_DEG",
    "HEIGHT_RANGE",
    "IMAGE_SIZE",
    "MAX_AXIS_OFFSET",
    "WORKSPACE_CENTRE_BASE",
    "CameraPose",
    "RobotCameraError",
    "look_at_rotation",
    "nominal_pose",
    "pose_in_range",
    "sample_pose",
]


class RobotCameraError(PalmcastError, ValueError):
    """A camera pose or range given to this module is invalid."""


# Workspace centre in the robot base frame (m): 0.55 m in front of the base, on the table top.
WORKSPACE_CENTRE_BASE: tuple[float, float, float] = (0.55, 0.0, 0.0)

# The range a robot-camera pose may fall in (workspace frame; metres, radians).
DISTANCE_RANGE: tuple[float, float] = (0.8, 1.4)
HEIGHT_RANGE: tuple[float, float] = (0.4, 0.9)
AZIMUTH_RANGE: tuple[float, float] = (np.deg2rad(15.0), np.deg2rad(70.0))  # |azimuth|
MAX_AXIS_OFFSET: float = float(np.deg2rad(15.0))

# Nominal pose: the far-right corner (58° round from the far edge), 1.1 m from the centre, 0.65 m above the table.
NOMINAL_AZIMUTH: float = float(np.deg2rad(-58.0))
NOMINAL_DISTANCE: float = 1.1
NOMINAL_HEIGHT: float = 0.65
# It looks a little above and behind the centre so the arm stays in view.
NOMINAL_LOOK_AT: tuple[float, float, float] = (-0.05, 0.0, 0.10)

# Randomisation used by the robot world (strictly inside the range above).
SAMPLE_AZIMUTH_JITTER: float = float(np.deg2rad(8.0))
SAMPLE_DISTANCE_RANGE: tuple[float, float] = (1.0, 1.2)
SAMPLE_HEIGHT_RANGE: tuple[float, float] = (0.55, 0.75)
SAMPLE_LOOK_AT_JITTER: float = 0.03  # m, uniform in x and y around the centre
SAMPLE_ROLL_JITTER: float = float(np.deg2rad(2.0))

# Intrinsics: vertical field of view (degrees) and (width, height) in pixels.
FOVY_DEG: float = 45.0
IMAGE_SIZE: tuple[int, int] = (320, 240)


@dataclass(frozen=True)
class CameraPose:
    """A camera centre and the point it looks at, in the workspace frame (m), plus roll (rad)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    roll: float = 0.0

    def rotation(self) -> np.ndarray:
        """OpenCV camera-to-workspace rotation (3, 3): columns are camera x right, y down, z forward."""
        return look_at_rotation(np.asarray(self.position), np.asarray(self.look_at), self.roll)

    def in_base(self) -> CameraPose:
        """The same pose with positions shifted into the robot base frame."""
        off = np.asarray(WORKSPACE_CENTRE_BASE)
        return CameraPose(
            tuple(float(v) for v in np.asarray(self.position) + off),
            tuple(float(v) for v in np.asarray(self.look_at) + off),
            self.roll,
        )


def look_at_rotation(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """OpenCV camera-to-world rotation for a camera at ``position`` looking at ``target``.

    ``z = (target − position)/‖·‖``, ``x = z × up / ‖·‖`` with ``up = +z_world`` (so image
    x points right and image y down), ``y = z × x``; then a roll about ``z``.
    """
    z = np.asarray(target, float) - np.asarray(position, float)
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise RobotCameraError("robot_camera.py: camera position equals its look-at point")
    z = z / n
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(x) < 1e-6:
        raise RobotCameraError(
            "robot_camera.py: camera looks straight up or down; roll is undefined"
        )
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return np.stack([x, y, z], axis=1)  # (3, 3)


def _from_spherical(azimuth: float, distance: float, height: float) -> np.ndarray:
    if height >= distance:
        raise RobotCameraError(
            f"robot_camera.py: height {height} must be below distance {distance}"
        )
    horizontal = np.sqrt(distance**2 - height**2)
    return np.array([horizontal * np.cos(azimuth), horizontal * np.sin(azimuth), height])


def nominal_pose() -> CameraPose:
    """The robot camera's nominal pose (workspace frame)."""
    pos = _from_spherical(NOMINAL_AZIMUTH, NOMINAL_DISTANCE, NOMINAL_HEIGHT)
    return CameraPose(tuple(float(v) for v in pos), NOMINAL_LOOK_AT)


def sample_pose(rng: np.random.Generator) -> CameraPose:
    """A randomised robot-camera pose (workspace frame), always inside the range."""
    az = NOMINAL_AZIMUTH + rng.uniform(-SAMPLE_AZIMUTH_JITTER, SAMPLE_AZIMUTH_JITTER)
    dist = rng.uniform(*SAMPLE_DISTANCE_RANGE)
    height = rng.uniform(*SAMPLE_HEIGHT_RANGE)
    look = rng.uniform(-SAMPLE_LOOK_AT_JITTER, SAMPLE_LOOK_AT_JITTER, size=2)
    roll = rng.uniform(-SAMPLE_ROLL_JITTER, SAMPLE_ROLL_JITTER)
    pos = _from_spherical(az, dist, height)
    return CameraPose(
        tuple(float(v) for v in pos),
        (
            NOMINAL_LOOK_AT[0] + float(look[0]),
            NOMINAL_LOOK_AT[1] + float(look[1]),
            NOMINAL_LOOK_AT[2],
        ),
        float(roll),
    )


def pose_in_range(position: np.ndarray, forward: np.ndarray) -> bool:
    """Whether a camera at ``position`` with optical axis ``forward`` (workspace frame) is in range.

    ``forward`` need not be unit length (e.g. the third column of an OpenCV
    camera-to-world rotation, or minus the third column of a MuJoCo camera's).
    """
    c = np.asarray(position, float).reshape(3)
    f = np.asarray(forward, float).reshape(3)
    nf = np.linalg.norm(f)
    if nf < 1e-12:
        raise RobotCameraError("robot_camera.py: forward direction has zero length")
    dist = float(np.linalg.norm(c))
    if not DISTANCE_RANGE[0] <= dist <= DISTANCE_RANGE[1]:
        return False
    if not HEIGHT_RANGE[0] <= c[2] <= HEIGHT_RANGE[1]:
        return False
    az = abs(float(np.arctan2(c[1], c[0])))
    if not AZIMUTH_RANGE[0] <= az <= AZIMUTH_RANGE[1]:
        return False
    to_centre = -c / dist
    angle = float(np.arccos(np.clip(np.dot(f / nf, to_centre), -1.0, 1.0)))
    return angle <= MAX_AXIS_OFFSET
