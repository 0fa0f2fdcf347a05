"""Oracle trajectories: scripted from the true object geometry, written as trajectory rows.

The oracle reads the scene's true geometry (handle sites, joint axes, free-body
poses), scripts T TCP poses that do the task, turns them into palm poses
(``gripper.palm_from_tcp``) and projects them through the camera
(``inverse_projection.project_palm``) into rows ``h`` (T, 8) — the same space
the model predicts in — so that it goes through exactly the deployment path the
model's predictions take (depth rule included).

Scripts (waypoint 1 is the grasp, 2..T the motion, evenly spaced):

- drawers: grasp the bar tilted 45° between "down" and "into the front" (the
  hand stays clear of the table and of the other handle), pull out along the
  handle's normal to 80% of the travel, or push in to closed;
- door / toaster: grasp the bar (door: horizontally; toaster: tilted), then
  follow the arc about the hinge to 80% open, or back to closed;
- bowl: grasp the front rim from above, lift 2 cm, carry it by the goal offset,
  put it down;
- veggies: sweep the spatula through the pieces' cluster along the goal offset, stopping
  short of the goal by the pile's lead, so that the pieces' centroid lands on it.

:func:`human_shaped_trajectory` is the same script preceded by a human's approach
(a clip of a person starts before contact): a perfect forecast of a human clip. It
is a probe of the deployment path (``scripts/deploy_probe.py``), not a policy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from palmcast.deploy.gripper import palm_from_tcp
from palmcast.deploy.inverse_projection import CameraCalibration, project_palm
from palmcast.world import objects as obj
from palmcast.world.panda import SPATULA_REACH
from palmcast.world.robot import RobotScene

__all__ = ["HORIZON", "human_shaped_trajectory", "oracle_tcp_poses", "oracle_trajectory", "true_calibration"]

HORIZON = 7
_TARGET_OPEN = 0.8  # fraction of the range the oracle opens to
_OVERSHOOT = 0.1  # closing aims this far past closed (the joint limit stops the part)
_TILT = np.deg2rad(45.0)
# how far the pushed pile's centroid leads the blade beyond one piece's half-size (m)
_VEGGIE_PILE = 0.01
# a human's ready pose relative to the contact, as the smoke world scripts it (palmcast.synth.script):
# 14 cm out of the front (fronts face −y) and 6 cm up
READY_OFFSET = (0.0, -0.14, 0.06)


def true_calibration(scene: RobotScene) -> CameraCalibration:
    """The scene camera's true calibration (what a perfect ``calibrate`` stage would give)."""
    return CameraCalibration(scene.camera_intrinsics(), scene.image_size, scene.camera_to_base())


def _frame(approach: np.ndarray, bar: np.ndarray) -> np.ndarray:
    """TCP rotation with z = ``approach`` and closing axis y across the ``bar``."""
    z = approach / np.linalg.norm(approach)
    y = np.cross(z, bar)
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def _articulated(scene: RobotScene, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    m, d, info, task = scene.model, scene.data, scene.info, scene.layout.task
    role = "top" if "top_drawer" in task else "bottom" if "bottom_drawer" in task else "hinge"
    handle = "top_handle" if role == "top" else "bottom_handle" if role == "bottom" else "handle"
    p_h, r_h = obj.site_frame(m, d, info, handle)
    bar, normal = r_h[:, 0], r_h[:, 2]
    down = np.array([0.0, 0.0, -1.0])
    lo, hi = info.joint_ranges[role]
    q0 = scene.object_state().joints[role]
    q1 = lo + _TARGET_OPEN * (hi - lo) if task.startswith("open") else lo - _OVERSHOOT * (hi - lo)
    ks = np.linspace(0.0, 1.0, horizon)
    if info.kind == "door":
        r0 = _frame(-normal, bar)
    else:
        approach = np.cos(_TILT) * -normal + np.sin(_TILT) * down
        if (
            info.kind == "toaster" and normal[2] > 0.2
        ):  # an open toaster door faces up: come from above
            approach = -normal + 0.3 * down
        r0 = _frame(approach, bar)
    if info.kind == "drawers":
        pos = p_h[None] + (q1 - q0) * ks[:, None] * normal[None]
        return pos, np.repeat(r0[None], horizon, axis=0)
    anchor, axis = obj.joint_axis_world(m, d, info, role)
    pos, rot = [], []
    for k in ks:
        rk = _rot_about(axis, (q1 - q0) * k)
        pos.append(anchor + rk @ (p_h - anchor))
        rot.append(rk @ r0)
    return np.array(pos), np.array(rot)


def _bowl(scene: RobotScene, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    p_s, r_s = obj.site_frame(scene.model, scene.data, scene.info, "grasp")
    radial = r_s[:, 2] * np.array([1.0, 1.0, 0.0])
    r0 = _frame(np.array([0.0, 0.0, -1.0]), np.cross(radial, [0.0, 0.0, 1.0]))
    p0 = p_s - np.array([0.0, 0.0, 0.015])
    off = np.array([*scene.layout.goal_offset, 0.0])
    ks = np.linspace(0.0, 1.0, horizon)
    lift = 0.02 * np.minimum(1.0, 3.0 * np.minimum(ks, 1.0 - ks))  # up, carry, down
    pos = p0[None] + ks[:, None] * off[None] + lift[:, None] * np.array([0.0, 0.0, 1.0])
    return pos, np.repeat(r0[None], horizon, axis=0)


def _veggies(scene: RobotScene, horizon: int, table_height: float) -> tuple[np.ndarray, np.ndarray]:
    state = scene.object_state()
    pieces = np.array([state.poses[k][:3] for k in sorted(state.poses)])
    centre = pieces.mean(axis=0)
    off = np.array([*scene.layout.goal_offset, 0.0])
    u = off / np.linalg.norm(off)
    spread = float(np.max(np.abs((pieces - centre)[:, :2] @ u[:2]))) + 0.035
    # The pushed pieces come to rest in front of the blade, not under the TCP: one piece's
    # half-size ahead at least, more where they pile up two deep (measured: the pile's
    # centroid leads the TCP by 0.8-4.8 cm, mean 2.8 cm). Stop the blade that much short of
    # the goal, so that the pieces' centroid — not the blade — lands on it.
    lead = scene.info.params.piece_size + _VEGGIE_PILE
    start, end = centre - spread * u, centre + off - lead * u
    z = table_height + scene.info.params.board_thickness + 0.006 + SPATULA_REACH
    ks = np.linspace(0.0, 1.0, horizon)
    pos = start[None] + ks[:, None] * (end - start)[None]
    pos[:, 2] = z
    y = u
    zax = np.array([0.0, 0.0, -1.0])
    r0 = np.stack([np.cross(y, zax), y, zax], axis=1)
    return pos, np.repeat(r0[None], horizon, axis=0)


def oracle_tcp_poses(scene: RobotScene, horizon: int = HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """The oracle's TCP positions (T, 3) and rotations (T, 3, 3) in the base frame."""
    kind = scene.layout.kind
    if kind == "bowl":
        return _bowl(scene, horizon)
    if kind == "veggies":
        return _veggies(scene, horizon, 0.0)
    return _articulated(scene, horizon)


def oracle_trajectory(
    scene: RobotScene, calib: CameraCalibration | None = None, horizon: int = HORIZON
) -> np.ndarray:
    """The oracle's rows ``h`` (T, 8), projected through ``calib`` (default: the true camera)."""
    calib = calib or true_calibration(scene)
    pos, rot = oracle_tcp_poses(scene, horizon)
    palm = [palm_from_tcp(p, r) for p, r in zip(pos, rot, strict=True)]
    return project_palm(np.array([p for p, _ in palm]), np.array([r for _, r in palm]), calib)


def human_shaped_trajectory(
    scene: RobotScene,
    calib: CameraCalibration | None = None,
    horizon: int = HORIZON,
    approach_rows: int = 2,
    ready_offset: tuple[float, float, float] = READY_OFFSET,
) -> np.ndarray:
    """Rows ``h`` (T, 8) of a perfect human-like forecast: ready pose → pre-contact → the oracle's script.

    Row 1 is the ready pose (``ready_offset`` from the contact palm pose), rows
    2..``approach_rows`` close in on the contact along that line, and the last
    ``horizon − approach_rows`` rows are the oracle's grasp and motion. The hand's
    rotation is the contact's throughout the approach.
    """
    if not 1 <= approach_rows < horizon - 1:
        raise ValueError(f"oracle.py: approach_rows={approach_rows} must be in [1, horizon − 2]")
    calib = calib or true_calibration(scene)
    pos, rot = oracle_tcp_poses(scene, horizon - approach_rows)
    palm = [palm_from_tcp(p, r) for p, r in zip(pos, rot, strict=True)]
    p = np.array([q for q, _ in palm])
    r = np.array([q for _, q in palm])
    ready = p[0] + np.asarray(ready_offset, float)
    # evenly spaced on the way in, the last approach row 6 cm short of the contact (the script's pre-contact)
    pre = p[0] + (ready - p[0]) * min(1.0, 0.06 / max(float(np.linalg.norm(ready - p[0])), 1e-9))
    approach = ready[None] + np.linspace(0.0, 1.0, approach_rows)[:, None] * (pre - ready)[None]
    points = np.vstack([approach, p])
    rotations = np.concatenate([np.repeat(r[:1], approach_rows, axis=0), r])
    return project_palm(points, rotations, calib)
