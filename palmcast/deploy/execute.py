"""Execute a palm trajectory on the simulated Panda: waypoints → IK → physics.

1. Rows ``h`` (T, 8) → palm poses in the base frame (``inverse_projection``,
   with the trial's depth rule) → TCP targets (``gripper``). Orientation
   ``absolute`` uses the predicted hand rotation as it is; ``relative`` applies
   the hand's rotation since the first row, ``R_t R_1ᵀ``, to the object's
   default grasp (:func:`default_grasp`).
2. A pre-grasp waypoint ``approach_distance`` back along the first target's
   approach axis, then the T targets. Each is solved by IK from the previous
   solution (``ik``) through sub-targets on the straight line (and slerp)
   between them; unreachable ones are reported and the best joint values are
   used anyway (the robot does not get stuck on a difficult pose). Each target
   orientation is replaced by its half-turn twin about the approach axis when
   that is nearer to the previous one (the parallel gripper is symmetric).
3. Physics: joint targets are interpolated linearly over ``segment_time`` per
   waypoint and sent to the Panda's position actuators. At the first waypoint
   the gripper closes when the object lies within ``grasp_distance`` of the TCP
   or touches the robot (our choice; the paper does not say); with
   ``grasp_at='reach'`` it may instead close at the first later waypoint that
   comes within ``grasp_distance`` — a human clip starts before contact, so a
   forecast reaches the handle at row 2–4, not 1. It opens after the last
   waypoint and the TCP backs off. Grasps hold by friction only.
4. **Veggies**: the gripper holds a spatula from the start; the targets keep
   their image-derived planar path but are put in the table plane with the
   blade's lower edge ``veggies_clearance`` (< 1 cm) above the board, the
   gripper pointing down and the blade facing the direction of motion.

:func:`execute_trajectory` returns an :class:`ExecutionResult` with the
success, the failure mode, the initial and final object states and the TCP path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from palmcast.config import one_of
from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.gripper import PALM_TO_TCP, R_HAND_TCP, nearest_grasp, tcp_from_palm
from palmcast.deploy.ik import IKParams, IKResult, PandaIK, rotation_angle
from palmcast.deploy.inverse_projection import (
    DEPTH_RULES,
    CameraCalibration,
    inverse_project,
    rays_on_plane,
)
from palmcast.deploy.refine import RefineParams, refine_contact
from palmcast.world import success as crit
from palmcast.world.objects import ObjectState
from palmcast.world.panda import SPATULA_REACH
from palmcast.world.robot import FINGER_OPEN, RobotScene

__all__ = [
    "CRITERIA",
    "ORIENTATIONS",
    "ExecuteParams",
    "ExecutionResult",
    "default_grasp",
    "execute_trajectory",
    "tcp_targets",
]

CRITERIA: tuple[str, ...] = ("task", "change", "goal")
ORIENTATIONS: tuple[str, ...] = ("absolute", "relative")
GRASP_AT: tuple[str, ...] = ("first", "reach")


@dataclass(frozen=True)
class ExecuteParams:
    """Execution knobs (seconds of simulated time, metres): ``trials.execute`` in ``pipeline.yaml``.

    The defaults are the study's choices (docs/robot.md, "Deployment"): a human
    clip starts before contact, so the palm may touch the visible surface at any of
    the first three rows (``depth_rule='surface'``, ``surface_rows=3``) and the gripper
    closes at the first waypoint that reaches the object (``grasp_at='reach'``).
    """

    depth_rule: str = "surface"  # how the first row gets its depth: one of DEPTH_RULES
    surface_rows: int = 3  # depth_rule "surface": the first rows that may touch a surface (0: all)
    orientation: str = (
        "absolute"  # or "relative": hand rotation since row 1 applied to default_grasp
    )
    segment_time: float = 0.35
    settle_time: float = 0.15
    close_time: float = 0.3
    release_time: float = 0.2
    approach_distance: float = 0.08
    via_distance: float = 0.22  # a first via point this far back along the approach axis
    retreat_distance: float = 0.06
    grasp_distance: float = 0.03
    # "first": the gripper may close only at the first waypoint; "reach": at the first waypoint
    # that comes within grasp_distance of the object (a human clip starts before contact)
    grasp_at: str = "reach"
    max_step: float = 0.05  # m between IK sub-targets along a segment
    max_turn: float = 0.25  # rad between IK sub-targets
    substep_iters: int = 15  # IK iterations per intermediate sub-target (the waypoint gets all)
    max_substeps: int = 12
    veggies_clearance: float = 0.006
    control_every: int = 10  # physics steps per control update
    ik: IKParams = field(default_factory=IKParams)
    refine: RefineParams = field(default_factory=RefineParams)  # grasp refinement from RGB-D (off: literal)

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (trials.execute.)
        for problem in (
            one_of("depth_rule", self.depth_rule, DEPTH_RULES),
            one_of("orientation", self.orientation, ORIENTATIONS),
            one_of("grasp_at", self.grasp_at, GRASP_AT),
        ):
            if problem:
                raise DeployInputError(problem)
        if not 0 < self.veggies_clearance <= 0.01:
            raise DeployInputError(f"veggies_clearance: {self.veggies_clearance} must be in (0, 0.01] m")
        if not isinstance(self.surface_rows, int) or self.surface_rows < 0:
            raise DeployInputError(f"surface_rows: {self.surface_rows!r} must be an int >= 0 (0: all rows)")
        if self.segment_time <= 0:
            raise DeployInputError(f"segment_time: {self.segment_time} must be > 0")
        if self.control_every < 1:
            raise DeployInputError(f"control_every: {self.control_every} must be >= 1")


@dataclass(frozen=True)
class ExecutionResult:
    """What one execution gave.

    ``tcp_path`` (N, 3): the TCP sampled at every control update; ``targets``
    (T, 3) and ``reached`` (T,): the TCP targets and whether IK met the
    tolerance; ``ik_ms``: IK wall time per waypoint; ``outcome``: tasks whose
    criterion holds at the end.
    """

    success: bool
    failure_mode: str
    outcome: tuple[str, ...]
    contact: bool
    grasped: bool
    initial_state: ObjectState
    final_state: ObjectState
    targets: np.ndarray
    reached: np.ndarray
    tcp_path: np.ndarray
    ik_ms: np.ndarray


def _down_rotation(direction: np.ndarray) -> np.ndarray:
    """TCP pointing down (z = −e_z), closing axis y along the planar ``direction``."""
    d = np.array([direction[0], direction[1], 0.0])
    n = np.linalg.norm(d)
    y = d / n if n > 1e-6 else np.array([0.0, 1.0, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


def tcp_targets(
    scene: RobotScene,
    h: np.ndarray,
    calib: CameraCalibration,
    params: ExecuteParams,
    depth_image: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """TCP target positions (T, 3) and rotations (T, 3, 3) in the base frame for rows ``h``."""
    if scene.layout.kind == "veggies":
        path = inverse_project(h, calib, "table")  # only the rotations are used
    else:
        path = inverse_project(h, calib, params.depth_rule, depth_image, surface_rows=params.surface_rows)
    hands = path.rotations_base  # (T, 3, 3)
    if params.orientation == "relative":
        # the hand's rotation since the first row, applied to the object's default grasp
        delta = np.einsum("tij,kj->tik", hands, hands[0])  # R_t R_1ᵀ (base frame)
        hands = np.einsum("tij,jk->tik", delta, default_grasp(scene.layout.kind) @ R_HAND_TCP.T)
    pts, rots = [], []
    for p, r in zip(path.points_base, hands, strict=True):
        pt, rt = tcp_from_palm(p, r)
        pts.append(pt)
        rots.append(rt)
    pos, rot = np.array(pts), np.array(rots)  # (T, 3), (T, 3, 3)
    if scene.layout.kind == "veggies":
        # in the table plane: the palm of a downward hand sits PALM_TO_TCP above the TCP
        board_top = calib.table_height + scene.info.params.board_thickness
        z_tcp = board_top + params.veggies_clearance + SPATULA_REACH
        pos = rays_on_plane(h, calib, z_tcp + PALM_TO_TCP)
        pos[:, 2] = z_tcp
        r = _down_rotation(pos[-1] - pos[0])
        rot = np.repeat(r[None], len(pos), axis=0)
    return pos, rot


def default_grasp(kind: str) -> np.ndarray:
    """The TCP rotation (3, 3) of the default grasp per object kind (``orientation='relative'``).

    Fronts face ``−y`` in the robot world: drawers and toaster — approach tilted 45° down
    into ``+y``, closing across a horizontal bar; door — approach along ``+y``, closing
    across a vertical bar; bowl and veggies — pointing down.
    """
    c = np.sqrt(0.5)
    if kind in ("drawers", "toaster"):
        z = np.array([0.0, c, -c])
        y = np.cross(z, [1.0, 0.0, 0.0])
    elif kind == "door":
        z = np.array([0.0, 1.0, 0.0])
        y = np.cross(z, [0.0, 0.0, 1.0])
    else:
        z = np.array([0.0, 0.0, -1.0])
        y = np.array([0.0, 1.0, 0.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


class _Runner:
    """Steps the physics with interpolated joint targets, watching contacts."""

    def __init__(self, scene: RobotScene, params: ExecuteParams, on_step: Callable[[], None] | None = None) -> None:
        self.scene, self.p, self.on_step = scene, params, on_step
        m = scene.model
        obj_bodies = {
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in scene.info.bodies.values()
        }
        tool = set(scene.robot_body_ids.tolist())
        if scene.spatula_body_id >= 0:
            tool.add(scene.spatula_body_id)
        self.obj_geom = np.isin(m.geom_bodyid, list(obj_bodies))
        self.tool_geom = np.isin(m.geom_bodyid, list(tool))
        self.obj_geom_ids = np.flatnonzero(self.obj_geom & (m.geom_contype > 0))
        self.contact = False
        self.path: list[np.ndarray] = []
        self.q = scene.arm_q()
        self.fingers = float(scene.data.ctrl[scene.actuator_ids[7]])
        self.dt = m.opt.timestep * params.control_every
        self._probe, self._probe_radius = _probe_geom(scene)

    def _watch(self) -> None:
        d = self.scene.data
        if not self.contact and d.ncon:
            g = d.contact.geom[: d.ncon]  # (ncon, 2)
            a, b = self.obj_geom[g[:, 0]], self.obj_geom[g[:, 1]]
            ta, tb = self.tool_geom[g[:, 0]], self.tool_geom[g[:, 1]]
            self.contact = bool(np.any((a & tb) | (b & ta)))
        self.path.append(self.scene.tcp_pose()[0])

    def move(self, q_to: np.ndarray, duration: float, fingers: float | None = None) -> None:
        """Interpolate arm targets to ``q_to`` (and fingers) over ``duration`` seconds."""
        n = max(1, int(round(duration / self.dt)))
        q_from, f_from = self.q.copy(), self.fingers
        f_to = self.fingers if fingers is None else fingers
        act = self.scene.actuator_ids
        for k in range(1, n + 1):
            a = k / n
            self.scene.data.ctrl[act[:7]] = (1 - a) * q_from + a * q_to
            self.scene.data.ctrl[act[7:]] = (1 - a) * f_from + a * f_to
            self.scene.step(self.p.control_every)
            self._watch()
            if self.on_step is not None:
                self.on_step()
        self.q, self.fingers = np.asarray(q_to, float).copy(), f_to

    def follow(self, qs: list[np.ndarray], duration: float) -> None:
        """Move through the joint values ``qs`` in ``duration`` seconds (equal time each)."""
        for q in qs:
            self.move(q, duration / len(qs))

    def near_object(self, radius: float, ever_touched: bool = True) -> bool:
        """Whether a collidable object geom lies within ``radius`` of the TCP, or touches the robot.

        ``ever_touched``: a touch at any time so far counts (else only the distance now does).
        """
        m, d = self.scene.model, self.scene.data
        if ever_touched and self.contact:
            return True
        fromto = np.zeros(6)
        # a probe sphere at the TCP: distances from its centre to every object geom
        for gid in self.obj_geom_ids:
            dist = mujoco.mj_geomDistance(m, d, int(gid), int(self._probe), radius + 0.05, fromto)
            if dist - self._probe_radius <= radius:
                return True
        return False


def _plan_segment(
    ik: PandaIK,
    q: np.ndarray,
    p0: np.ndarray,
    r0: np.ndarray,
    p1: np.ndarray,
    r1: np.ndarray,
    params: ExecuteParams,
) -> tuple[list[np.ndarray], IKResult]:
    """Joint values along the straight line (and slerp) from pose 0 to pose 1; the last one is the waypoint's IK."""
    dist, turn = float(np.linalg.norm(p1 - p0)), rotation_angle(r0, r1)
    n = int(np.ceil(max(dist / params.max_step, turn / params.max_turn, 1.0)))
    n = min(n, params.max_substeps)  # far-off (unreachable) targets must not cost more
    key = Rotation.from_matrix(np.stack([r0, r1]))
    alphas = [k / n for k in range(1, n + 1)]
    # all sub-target rotations in one call: scipy's rotations are per-element C loops, so each
    # equals slerp([a]) bit for bit, at the cost of one call rather than n
    rots = Slerp([0.0, 1.0], key)(alphas).as_matrix()
    qs: list[np.ndarray] = []
    res: IKResult | None = None
    for k, (a, r_a) in enumerate(zip(alphas, rots, strict=True), start=1):
        iters = None if k == n else params.substep_iters
        res = ik.solve(q, (1 - a) * p0 + a * p1, r_a, p0, r0, iters)
        q = res.q
        qs.append(q)
    assert res is not None
    return qs, res


def _probe_geom(scene: RobotScene) -> tuple[int, float]:
    gid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "panda/tcp_probe")
    if gid < 0:
        raise DeployInputError(
            "execute.py: the scene lacks geom 'panda/tcp_probe'; build it with palmcast.world.robot"
        )
    return gid, float(scene.model.geom_size[gid, 0])


def execute_trajectory(
    scene: RobotScene,
    h: np.ndarray,
    calib: CameraCalibration,
    params: ExecuteParams | None = None,
    depth_image: np.ndarray | None = None,
    criterion: str = "task",
    ik: PandaIK | None = None,
    on_step: Callable[[], None] | None = None,
) -> ExecutionResult:
    """Run rows ``h`` (T, 8) on ``scene`` from its current state; score the trial.

    ``on_step`` is called after every control step (a trial clip's frame recorder).
    ``criterion``: ``task`` (the task's own criterion), ``change`` (any outcome of
    the object, the paper's Table 1) or ``goal`` (the task's goal, Table 2/3).
    ``depth_image`` is needed for the ``depth`` and ``surface`` rules (rendered here if None).
    """
    params = params or ExecuteParams()
    if criterion not in CRITERIA:
        raise DeployInputError(f"execute.py: criterion={criterion!r}; valid: {', '.join(CRITERIA)}")
    if (params.depth_rule != "table" or params.refine.enabled) and depth_image is None:
        depth_image = scene.render_rgbd()[1]
    h, _ = refine_contact(h, depth_image, calib, params.refine)  # identity unless refine.enabled
    pos, rot = tcp_targets(scene, h, calib, params, depth_image)
    # the parallel gripper's half-turn twin of each target, whichever needs less wrist travel
    ref = scene.tcp_pose()[1]
    for t in range(len(rot)):
        rot[t] = ref = nearest_grasp(rot[t], ref)
    ik = ik or PandaIK(params.ik)
    initial = scene.object_state()
    run = _Runner(scene, params, on_step)
    veggies = scene.layout.kind == "veggies"

    # waypoints: via point and pre-grasp back along the approach axis (up, for veggies), then the targets
    back = np.array([0.0, 0.0, 1.0]) if veggies else -rot[0][:, 2]
    way_p = np.vstack(
        [pos[0] + params.via_distance * back, pos[0] + params.approach_distance * back, pos]
    )
    way_r = np.concatenate([rot[:1], rot[:1], rot])
    p_prev, r_prev = scene.tcp_pose()
    q = scene.arm_q()
    paths: list[list[np.ndarray]] = []
    sols: list[IKResult] = []
    ik_ms = []
    for p, r in zip(way_p, way_r, strict=True):
        t0 = time.perf_counter()
        qs, res = _plan_segment(ik, q, p_prev, r_prev, p, r, params)
        ik_ms.append(1000 * (time.perf_counter() - t0))
        paths.append(qs)
        sols.append(res)
        q, p_prev, r_prev = res.q, p, r

    run.follow(paths[0], 2 * params.segment_time)
    run.follow(paths[1], params.segment_time)
    run.follow(paths[2], params.segment_time)
    run.move(run.q, params.settle_time)
    grasped = False
    if not veggies and run.near_object(params.grasp_distance):
        run.move(run.q, params.close_time, fingers=0.0)
        grasped = True
    for qs in paths[3:]:
        run.follow(qs, params.segment_time)
        if params.grasp_at == "reach" and not grasped and not veggies and run.near_object(
            params.grasp_distance, ever_touched=False
        ):
            run.move(run.q, params.settle_time)
            run.move(run.q, params.close_time, fingers=0.0)
            grasped = True
    run.move(run.q, params.settle_time)
    if grasped:
        run.move(run.q, params.release_time, fingers=FINGER_OPEN)
    # back off along the approach axis (up, for veggies)
    back = np.array([0.0, 0.0, 1.0]) if veggies else -rot[-1][:, 2]
    qs, _ = _plan_segment(
        ik, run.q, pos[-1], rot[-1], pos[-1] + params.retreat_distance * back, rot[-1], params
    )
    run.follow(qs, params.segment_time)
    run.move(run.q, params.settle_time)

    final = scene.object_state()
    info, task = scene.info, scene.layout.task
    outcome = crit.outcomes(info, initial, final)
    if criterion == "change":
        ok = bool(outcome)
    elif criterion == "goal":
        ok = crit.goal_reached(task, info, initial, final, scene.layout.goal_offset)
    else:
        ok = crit.task_success(task, info, initial, final)
    mode = crit.classify_failure(task, info, initial, final, run.contact, ok)
    return ExecutionResult(
        success=ok,
        failure_mode=mode,
        outcome=outcome,
        contact=run.contact,
        grasped=grasped,
        initial_state=initial,
        final_state=final,
        targets=pos,
        reached=np.array([s.reached for s in sols[2:]]),
        tcp_path=np.array(run.path),
        ik_ms=np.array(ik_ms),
    )
