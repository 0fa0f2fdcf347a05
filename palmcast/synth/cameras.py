"""Cameras of the smoke world: intrinsics, egocentric head motion, fixed third-person views.

Conventions. A camera pose is ``(c, R)``: centre ``c`` (3,) in the world and an
OpenCV camera-to-world rotation ``R`` (3, 3) whose columns are the camera's x
(right), y (down) and z (forward) axes. MuJoCo cameras look down ``−z`` with
``y`` up, so the MuJoCo camera rotation is ``R · diag(1, −1, −1)``. Intrinsics
of a MuJoCo camera with vertical field of view ``fovy`` at ``W × H``:
``fy = (H/2) / tan(fovy/2)``, ``fx = fy``, ``cx = (W − 1)/2``, ``cy = (H − 1)/2``.

Two kinds of egocentric head (``synthesize.viewpoints``). ``robot_range`` (the default,
:class:`ViewHead`): per action, a viewpoint drawn to span the robot camera's distance, height
and yaw off the object's front (``VIEW_*`` below; ``palmcast.world.robot_camera``), with the
gaze decoupled from the contact: the contact is put at a random pixel of the central ~70% of
the frame. ``ego_locked`` (:class:`EgoHead`, the former world kept for an ablation): a head
close in front of the counter whose gaze follows the attended object, every frame kept out of
the robot camera's range.

Robot-camera exclusion (``ego_locked`` only). The robot world's camera range lives in
``palmcast.world.robot_camera`` (a workspace frame with the same axes as the
kitchen's — objects face ``−y`` in both — centred on an object on the table).
:func:`in_robot_range` checks a pose against it with every object placement as
the workspace centre; egocentric heads stay roughly in front of the object
they look at and third-person views sit at least 1 m above the counter, so
neither ever falls in that range (checked per frame by the recorder).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from palmcast.world import robot_camera as rc

__all__ = [
    "CameraPose",
    "EgoHead",
    "View",
    "ViewHead",
    "sample_view_head",
    "ThirdPerson",
    "in_robot_range",
    "intrinsics",
    "look_at",
    "mujoco_quat",
    "ego_path_in_range",
    "sample_ego_head",
    "sample_third_person",
]

_FLIP = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraPose:
    """Camera centre ``position`` (3,) and OpenCV camera-to-world ``rotation`` (3, 3)."""

    position: np.ndarray
    rotation: np.ndarray

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """OpenCV camera coordinates of world points ``(..., 3)``: ``Rᵀ (p − c)``."""
        return (np.asarray(points, float) - self.position) @ self.rotation

    def matrix(self) -> np.ndarray:
        """The 4 × 4 camera-to-world transform."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.position
        return t


def intrinsics(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """The 3 × 3 pinhole matrix of a MuJoCo camera (square pixels)."""
    fy = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[fy, 0.0, (width - 1) / 2.0], [0.0, fy, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def look_at(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> CameraPose:
    """A camera at ``position`` looking at ``target``, image x level with the ground (then ``roll``)."""
    return CameraPose(
        np.asarray(position, float),
        rc.look_at_rotation(np.asarray(position), np.asarray(target), roll),
    )


def mujoco_quat(pose: CameraPose) -> np.ndarray:
    """The MuJoCo camera quaternion (4,) for an OpenCV pose."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (pose.rotation @ _FLIP).ravel())
    return q


def in_robot_range(pose: CameraPose, centres: list[np.ndarray]) -> bool:
    """Whether ``pose`` falls in the robot camera's range for any workspace centre in ``centres``."""
    forward = pose.rotation[:, 2]
    return any(rc.pose_in_range(pose.position - np.asarray(c, float), forward) for c in centres)


@dataclass(frozen=True)
class EgoHead:
    """A head-mounted camera's per-video parameters.

    The head stands ``back`` metres in front of the counter's front edge (``y = front_y −
    back``), ``height`` above the counter, and follows the object it attends to in x
    (``x = focus_x + x_offset``), with a gentle sway (``sway`` m, ``sway_hz``) and look-at
    jitter; ``pitch_bias`` lowers (> 0) or raises the gaze (m at the target).
    """

    back: float
    height: float
    x_offset: float
    fovy: float
    sway: float
    sway_hz: tuple[float, float, float]
    phase: tuple[float, float, float]
    pitch_bias: float
    roll: float

    def pose(self, t: float, focus: np.ndarray, front_y: float, counter_h: float) -> CameraPose:
        """The camera at time ``t`` (s) attending to world point ``focus`` (3,)."""
        s = np.array(
            [np.sin(2 * np.pi * f * t + p) for f, p in zip(self.sway_hz, self.phase, strict=True)]
        )
        pos = np.array(
            [
                focus[0] + self.x_offset + self.sway * s[0],
                front_y - self.back + 0.5 * self.sway * s[1],
                counter_h + self.height + 0.5 * self.sway * s[2],
            ]
        )
        target = np.asarray(focus, float) + np.array(
            [0.6 * self.sway * s[1], 0.0, -self.pitch_bias + 0.8 * self.sway * s[0]]
        )
        return look_at(pos, target, self.roll + 0.01 * s[2])


def ego_path_in_range(
    head: EgoHead,
    times: np.ndarray,
    foci: np.ndarray,
    front_y: float,
    counter_h: float,
    centres: list[np.ndarray],
) -> bool:
    """Whether any pose of ``head`` along ``(times (N,), foci (N, 3))`` falls in the robot camera's range."""
    return any(
        in_robot_range(head.pose(float(t), f, front_y, counter_h), centres)
        for t, f in zip(times, foci, strict=True)
    )


def sample_ego_head(rng: np.random.Generator) -> EgoHead:
    """Random head parameters: height 0.45–0.65 m over the counter, 0.3–0.45 m back from its edge."""
    return EgoHead(
        back=float(rng.uniform(0.30, 0.45)),
        height=float(rng.uniform(0.45, 0.65)),
        x_offset=float(rng.uniform(-0.1, 0.1)),
        fovy=float(rng.uniform(52.0, 62.0)),
        sway=float(rng.uniform(0.004, 0.012)),
        sway_hz=tuple(float(v) for v in rng.uniform(0.2, 0.7, 3)),  # type: ignore[arg-type]
        phase=tuple(float(v) for v in rng.uniform(0, 2 * np.pi, 3)),  # type: ignore[arg-type]
        pitch_bias=float(rng.uniform(-0.03, 0.06)),
        roll=float(rng.uniform(-0.04, 0.04)),
    )


# robot_range viewpoints, relative to the attended point (its contact) and the object's front.
# The robot camera: 0.8-1.4 m from the workspace centre, 0.4-0.9 m above the table, 22-53 deg
# off an object's front in the trial scenes, fovy 45 at 4:3 (palmcast.world.robot_camera).
VIEW_DISTANCE = (0.75, 1.40)  # m, camera centre to the attended point
VIEW_HEIGHT = (0.35, 0.90)  # m above the counter top
VIEW_YAW_DEG = (0.0, 60.0)  # |yaw| off the object's front, either side
VIEW_FOVY_DEG = (40.0, 65.0)
VIEW_CENTRAL = 0.70  # the contact lands anywhere in the central 70% of the frame (each axis)


@dataclass(frozen=True)
class View:
    """One action's viewpoint: ``distance`` to and ``height`` (above the counter) of the camera,
    ``yaw`` (rad) off the object's front, the pixel fractions ``(u, v)`` where the attended point
    appears, and ``roll`` (rad)."""

    distance: float
    height: float
    yaw: float
    u: float
    v: float
    roll: float


@dataclass(frozen=True)
class ViewHead:
    """A head that sees each action from its own :class:`View` (``views[k]`` for action ``k``), the
    object's front turned by ``fronts[k]`` (rad, 0 = facing −y), and moves between views in the gaps."""

    fovy: float
    views: tuple[View, ...]
    fronts: tuple[float, ...]
    width: int
    height: int
    sway: float
    sway_hz: tuple[float, float, float]
    phase: tuple[float, float, float]

    def pose(self, t: float, focus: np.ndarray, slot: float, counter_h: float) -> CameraPose:
        """The camera at time ``t`` attending to ``focus`` (3,) at viewpoint ``slot`` (see FrameSpec)."""
        i0 = int(np.clip(np.floor(slot), 0, len(self.views) - 1))
        i1 = min(i0 + 1, len(self.views) - 1)
        w = float(np.clip(slot - i0, 0.0, 1.0))
        a, b = self.views[i0], self.views[i1]
        mix = lambda x, y: (1 - w) * x + w * y  # noqa: E731
        dist, height = mix(a.distance, b.distance), mix(a.height, b.height)
        az = mix(self.fronts[i0] + a.yaw, self.fronts[i1] + b.yaw)
        u, v, roll = mix(a.u, b.u), mix(a.v, b.v), mix(a.roll, b.roll)
        focus = np.asarray(focus, float)
        s = np.array([np.sin(2 * np.pi * f * t + p) for f, p in zip(self.sway_hz, self.phase, strict=True)])
        dz = counter_h + height - focus[2]
        r = float(np.sqrt(max(dist**2 - dz**2, 0.2**2)))
        pos = focus + np.array([r * np.sin(az), -r * np.cos(az), dz]) + self.sway * s
        g = focus - pos
        f = (self.height / 2.0) / np.tan(np.deg2rad(self.fovy) / 2.0)
        # pan/tilt away from the attended point so that it appears at (u, v) of the frame
        cam_az = np.arctan2(g[1], g[0]) + np.arctan((u - 0.5) * self.width / f)
        cam_el = np.arctan2(g[2], np.hypot(g[0], g[1])) + np.arctan((v - 0.5) * self.height / f)
        look = pos + np.array([np.cos(cam_el) * np.cos(cam_az), np.cos(cam_el) * np.sin(cam_az), np.sin(cam_el)])
        return look_at(pos, look, roll + 0.01 * s[2])


def sample_view_head(rng: np.random.Generator, fronts: list[float], width: int, height: int) -> ViewHead:
    """A robot_range head for a video whose actions face ``fronts`` (rad): one random View per action."""
    lo = (1.0 - VIEW_CENTRAL) / 2.0
    views = []
    for _ in fronts:
        dist = float(rng.uniform(*VIEW_DISTANCE))
        h = float(rng.uniform(VIEW_HEIGHT[0], min(VIEW_HEIGHT[1], 0.85 * dist)))
        yaw = float(np.deg2rad(rng.uniform(*VIEW_YAW_DEG)) * rng.choice([-1.0, 1.0]))
        views.append(View(dist, h, yaw, float(rng.uniform(lo, 1 - lo)), float(rng.uniform(lo, 1 - lo)),
                          float(rng.uniform(-0.04, 0.04))))
    return ViewHead(
        fovy=float(rng.uniform(*VIEW_FOVY_DEG)), views=tuple(views), fronts=tuple(float(f) for f in fronts),
        width=int(width), height=int(height), sway=float(rng.uniform(0.002, 0.008)),
        sway_hz=tuple(float(v) for v in rng.uniform(0.2, 0.7, 3)),  # type: ignore[arg-type]
        phase=tuple(float(v) for v in rng.uniform(0, 2 * np.pi, 3)),  # type: ignore[arg-type]
    )


@dataclass(frozen=True)
class ThirdPerson:
    """A fixed camera high behind the person (≥ 1 m above the counter), looking at the counter."""

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float

    def pose(self) -> CameraPose:
        return look_at(np.array(self.position), np.array(self.target))


def sample_third_person(rng: np.random.Generator, front_y: float, counter_h: float) -> ThirdPerson:
    """A random high viewpoint behind the person: 1.0–1.3 m above the counter, 0.5–0.9 m back."""
    pos = (
        float(rng.uniform(-0.5, 0.5)),
        float(front_y - rng.uniform(0.5, 0.9)),
        float(counter_h + rng.uniform(1.0, 1.3)),
    )
    target = (float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.1, 0.1)), float(counter_h))
    return ThirdPerson(pos, target, float(rng.uniform(50.0, 60.0)))
