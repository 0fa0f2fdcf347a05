"""The robot world: a Franka Panda on a table with one object and a fixed RGB-D camera.

**Frames.** The world frame *is* the robot base frame: the base at the origin,
``+x`` forward, ``+z`` up. The table top is at the base's height (``z = 0``, as in
the paper). The workspace centre is ``robot_camera.WORKSPACE_CENTRE_BASE``.

**Robot.** The Panda (joint and site names, actuators, the TCP), the table and the
spatula are built by ``palmcast.world.panda`` from files a pip package installs (nothing is
downloaded); its public names are re-exported here.

**Scene.** One object from ``palmcast.world.objects`` with a randomized
placement (front facing ``−y``, towards the camera's side, yawed up to 20°
towards the robot) and a task-dependent initial state; randomized lights; the
camera ``robot_camera`` at a pose sampled by ``robot_camera.sample_pose``. For
``veggies`` a spatula (a free body held by friction between the closed fingers)
starts in the gripper.

**Hook for calibration.** :func:`build_scene_spec` returns the scene's MjSpec
before compiling (add a board body to it), and :meth:`RobotScene.from_spec`
compiles a spec made that way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from palmcast.tasks import TASK_OBJECT, TASKS
from palmcast.world import objects as obj
from palmcast.world import rendering
from palmcast.world import robot_camera as rc
from palmcast.world.panda import (
    SPATULA_HALF_THICKNESS,
    _add_spatula,
    _finish_panda,
    _panda_xml,
    _static_xml,
    panda_kinematics_model,
)
from palmcast.world.panda import SPATULA_REACH as SPATULA_REACH  # re-exported
from palmcast.world.panda import TCP_OFFSET as TCP_OFFSET  # re-exported

__all__ = [
    "ARM_JOINTS",
    "FINGER_OPEN",
    "HOME_Q",
    "STOW_Q",
    "TASK_OBJECT",
    "TASKS",
    "RobotScene",
    "RobotWorldError",
    "SceneLayout",
    "SceneParams",
    "build_scene_spec",
    "panda_kinematics_model",
    "sample_layout",
]


PRESETS: tuple[str, ...] = ("task", "drawers_half")

ARM_JOINTS: tuple[str, ...] = tuple(f"panda/joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("panda/finger_l", "panda/finger_r")
# Home: TCP 0.34 m in front of the base, 0.56 m up (above the tallest object), pointing down.
HOME_Q: tuple[float, ...] = (0.0, -0.6, 0.0, -2.0, 0.0, -0.171, 0.785)
# Stowed: folded back so the camera sees the whole workspace (goal images).
STOW_Q: tuple[float, ...] = (0.0, -1.6, 0.0, -3.0, 0.0, 1.9, 0.785)
FINGER_OPEN: float = 0.04


class RobotWorldError(obj.WorldError, ValueError):
    """A task, preset, parameter or name given to the robot world is invalid."""


@dataclass(frozen=True)
class SceneParams:
    """Knobs of the robot world (the trials stage passes these from ``pipeline.yaml``)."""

    width: int = rc.IMAGE_SIZE[0]
    height: int = rc.IMAGE_SIZE[1]
    fovy: float = rc.FOVY_DEG
    randomize_camera: bool = True
    timestep: float = 0.004

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (trials.scene.)
        for name in ("width", "height"):
            if getattr(self, name) < 16:
                raise RobotWorldError(f"{name}: {getattr(self, name)} px is too small; need >= 16")
        if not 10.0 <= self.fovy <= 120.0:
            raise RobotWorldError(f"fovy: {self.fovy} is outside [10, 120] degrees")


@dataclass(frozen=True)
class SceneLayout:
    """Everything random about one scene, drawn from its seed by :func:`sample_layout`."""

    task: str
    preset: str
    placement: obj.Placement
    initial_state: dict[str, float]
    goal_state: dict[str, float]
    goal_offset: tuple[float, float]  # free objects (bowl, veggies): planar goal displacement (m)
    camera: rc.CameraPose  # workspace frame
    lights: tuple[tuple[tuple[float, float, float], float], ...]  # (position, diffuse) each
    object_params: Any = None

    @property
    def kind(self) -> str:
        """The object kind of this task."""
        return TASK_OBJECT[self.task]


def _check_task(task: str, preset: str) -> None:
    if task not in TASK_OBJECT:
        raise RobotWorldError(f"robot.py: unknown task {task!r}; valid: {', '.join(TASKS)}")
    if preset not in PRESETS:
        raise RobotWorldError(f"robot.py: unknown preset {preset!r}; valid: {', '.join(PRESETS)}")
    if preset == "drawers_half" and TASK_OBJECT[task] != "drawers":
        raise RobotWorldError(f"robot.py: preset 'drawers_half' needs a drawer task, got {task!r}")


def _articulated_states(
    task: str, preset: str, params: Any, rng: np.random.Generator
) -> tuple[dict[str, float], dict[str, float]]:
    """Initial and goal joint values: open tasks start closed, close tasks start open."""
    kind = TASK_OBJECT[task]
    if kind == "drawers":
        full = params.travel
        roles = ("top", "bottom")
        target = "top" if "_top_" in task else "bottom"
    else:
        full = params.max_angle
        roles = ("hinge",)
        target = "hinge"
    opening = task.startswith("open")
    # a door opens towards the robot: half open is as far as the arm can come round it
    close_range = (0.35, 0.5) if kind == "door" else (0.55, 0.8)
    frac = rng.uniform(0.0, 0.04) if opening else rng.uniform(*close_range)
    init = {r: full * rng.uniform(0.0, 0.03) for r in roles}
    init[target] = full * frac
    if preset == "drawers_half":
        init = {"top": 0.0, "bottom": 0.5 * full}
    goal = dict(init)
    goal[target] = 0.8 * full if opening else 0.0
    return init, goal


def sample_layout(
    task: str, seed: int, params: SceneParams | None = None, preset: str = "task"
) -> SceneLayout:
    """The random layout of scene ``(task, seed)``: same inputs, same layout."""
    _check_task(task, preset)
    params = params or SceneParams()
    rng = np.random.default_rng([seed, TASKS.index(task), PRESETS.index(preset)])
    kind = TASK_OBJECT[task]
    # footprint centre in the base frame; objects face -y (towards the camera side)
    ranges = {
        "drawers": ((0.50, 0.58), (0.20, 0.26)),
        "door": ((0.46, 0.54), (0.18, 0.24)),
        "toaster": ((0.50, 0.58), (0.14, 0.20)),
        "bowl": ((0.45, 0.55), (-0.08, 0.02)),
        "veggies": ((0.45, 0.55), (-0.08, 0.02)),
    }
    (x0, x1), (y0, y1) = ranges[kind]
    # fronts face -y, turned up to 20° towards the robot (the door at least 6°: its handle is
    # on the far edge, near the end of the arm's reach)
    yaw_range = {"drawers": (-0.35, 0.05), "toaster": (-0.35, 0.05), "door": (-0.4, -0.1)}.get(
        kind, (-np.pi, np.pi)
    )
    placement = obj.Placement(
        float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), 0.0, float(rng.uniform(*yaw_range))
    )
    oparams = object_params(kind)
    init: dict[str, float] = {}
    goal: dict[str, float] = {}
    if kind in ("drawers", "door", "toaster"):
        init, goal = _articulated_states(task, preset, oparams, rng)
    ang = rng.uniform(-np.pi / 2 - 0.6, -np.pi / 2 + 0.6) * rng.choice([-1.0, 1.0])
    dist = 0.12 if kind == "bowl" else 0.10
    goal_offset = (float(dist * np.cos(ang)), float(dist * np.sin(ang)))
    camera = rc.sample_pose(rng) if params.randomize_camera else rc.nominal_pose()
    lights = []
    for base in ((0.3, -0.8, 1.6), (1.0, 0.6, 1.8)):
        jitter = rng.uniform(-0.25, 0.25, size=3)
        lights.append(
            (tuple(float(v) for v in np.asarray(base) + jitter), float(rng.uniform(0.3, 0.55)))
        )
    return SceneLayout(
        task, preset, placement, init, goal, goal_offset, camera, tuple(lights), oparams
    )


# ---------------------------------------------------------------------------------------------
# The scene


def object_params(kind: str) -> obj.ObjectParams:
    """The object parameters the robot world uses: the library defaults, except that the
    toaster's door hinge gets enough friction to stay where it is left (the library's
    0.3 N·m lets gravity swing a half-open door flat; real doors have a spring)."""
    if kind == "toaster":
        return obj.ToasterParams(dynamics=obj.JointDynamics(frictionloss=1.5))
    return obj.default_params(kind)


def build_scene_spec(
    kind: str, params: SceneParams | None = None
) -> tuple[mujoco.MjSpec, obj.ObjectInfo]:
    """The MjSpec of a robot scene holding one ``kind`` object, before compiling.

    The object stands at the canonical placement ``Placement(0, 0, 0, 0)``;
    :meth:`RobotScene.from_spec` moves it (and the camera and lights) to a
    layout after compiling. Add bodies here (e.g. a calibration board) before
    calling :meth:`RobotScene.from_spec`.
    """
    if kind not in obj.OBJECT_KINDS:
        raise RobotWorldError(
            f"robot.py: unknown object kind {kind!r}; valid: {', '.join(obj.OBJECT_KINDS)}"
        )
    params = params or SceneParams()
    spec = mujoco.MjSpec.from_string(_panda_xml(*_static_xml(params)))
    _finish_panda(spec)
    info = obj.build_object(spec, kind, kind, obj.Placement(), object_params(kind))
    if kind == "veggies":
        _add_spatula(spec)
    return spec, info


@dataclass
class _Compiled:
    """A compiled scene shared by the scenes of one kind, with its canonical object placement."""

    model: mujoco.MjModel
    info: obj.ObjectInfo
    roots: tuple[tuple[int, np.ndarray, np.ndarray], ...]  # (body id, pos0, quat0): static roots
    frees: tuple[tuple[int, np.ndarray], ...]  # (qpos address, qpos0[7]): free object bodies
    renderer: Any = None
    owner: int = 0


_CACHE: dict[tuple[str, SceneParams], _Compiled] = {}
_NEXT_OWNER = [0]


def _prepare(model: mujoco.MjModel, info: obj.ObjectInfo) -> _Compiled:
    names = set(info.bodies.values())
    roots, frees = [], []
    for i in range(model.nbody):
        if model.body(i).name not in names or model.body_parentid[i] != 0:
            continue
        if (
            model.body_jntnum[i]
            and model.jnt_type[model.body_jntadr[i]] == mujoco.mjtJoint.mjJNT_FREE
        ):
            adr = int(model.jnt_qposadr[model.body_jntadr[i]])
            frees.append((adr, model.qpos0[adr : adr + 7].copy()))
        else:
            roots.append((i, model.body_pos[i].copy(), model.body_quat[i].copy()))
    return _Compiled(model, info, tuple(roots), tuple(frees))


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _apply_layout(c: _Compiled, layout: SceneLayout, params: SceneParams) -> None:
    """Move the object, camera and lights of a compiled scene to ``layout`` (model fields only)."""
    m, pl = c.model, layout.placement
    qy = _yaw_quat(pl.yaw)
    for bid, pos0, quat0 in c.roots:
        m.body_pos[bid] = pl.to_world(pos0)
        mujoco.mju_mulQuat(m.body_quat[bid], qy, quat0)
    for adr, q0 in c.frees:
        m.qpos0[adr : adr + 3] = pl.to_world(q0[:3])
        mujoco.mju_mulQuat(m.qpos0[adr + 3 : adr + 7], qy, q0[3:])
    pose = layout.camera.in_base()
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "robot_camera")
    m.cam_pos[cam] = pose.position
    r_mj = pose.rotation() @ np.diag([1.0, -1.0, -1.0])  # MuJoCo camera: looks down -z, y up
    mujoco.mju_mat2Quat(m.cam_quat[cam], r_mj.ravel())
    m.cam_fovy[cam] = params.fovy
    for k, (pos, diffuse) in enumerate(layout.lights):
        lid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, f"light{k}")
        m.light_pos[lid] = pos
        target = np.asarray(rc.WORKSPACE_CENTRE_BASE) - np.asarray(pos)
        m.light_dir[lid] = target / np.linalg.norm(target)
        m.light_diffuse[lid] = diffuse


def _claim(c: _Compiled) -> int:
    _NEXT_OWNER[0] += 1
    c.owner = _NEXT_OWNER[0]
    return c.owner


@dataclass
class RobotScene:
    """A robot scene: model, data, the object's info, the layout; renders RGB-D.

    Build with :meth:`make` (task + seed; the compiled model and renderer of each
    object kind are cached per process and re-laid-out per scene, so a newer
    scene of the same kind invalidates an older one — use one at a time per
    kind, or ``make(..., shared=False)``) or :meth:`from_spec` (after editing the
    spec from :func:`build_scene_spec`; never shared).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    info: obj.ObjectInfo
    layout: SceneLayout
    params: SceneParams
    _compiled: _Compiled = field(repr=False)
    _token: int = field(repr=False)
    _ids: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def make(
        cls,
        task: str,
        seed: int,
        params: SceneParams | None = None,
        preset: str = "task",
        shared: bool = True,
    ) -> RobotScene:
        """The scene of ``(task, seed)``: sample its layout, lay out the (cached) model, reset."""
        params = params or SceneParams()
        layout = sample_layout(task, seed, params, preset)
        key = (layout.kind, params)
        if not shared:
            spec, info = build_scene_spec(layout.kind, params)
            return cls.from_spec(spec, info, layout, params)
        if key not in _CACHE:
            spec, info = build_scene_spec(layout.kind, params)
            _CACHE[key] = _prepare(spec.compile(), info)
        return cls._from_compiled(_CACHE[key], layout, params)

    @classmethod
    def from_spec(
        cls,
        spec: mujoco.MjSpec,
        info: obj.ObjectInfo,
        layout: SceneLayout,
        params: SceneParams | None = None,
    ) -> RobotScene:
        """Compile a spec from :func:`build_scene_spec` (plus your additions) and lay it out."""
        if layout.kind != info.kind:
            raise RobotWorldError(
                f"robot.py: layout is for a {layout.kind} scene but the spec holds a {info.kind}"
            )
        return cls._from_compiled(_prepare(spec.compile(), info), layout, params or SceneParams())

    @classmethod
    def _from_compiled(cls, c: _Compiled, layout: SceneLayout, params: SceneParams) -> RobotScene:
        _apply_layout(c, layout, params)
        scene = cls(c.model, mujoco.MjData(c.model), c.info, layout, params, c, _claim(c))
        scene._index()
        scene.reset()
        return scene

    def _check_live(self) -> None:
        if self._compiled.owner != self._token:
            raise RobotWorldError(
                f"robot.py: this {self.layout.kind} scene was superseded by a newer one sharing its "
                "model; finish one scene before making the next, or use make(..., shared=False)"
            )

    # -- ids ---------------------------------------------------------------------------------

    def _index(self) -> None:
        m = self.model
        jid = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINTS + FINGER_JOINTS
        ]
        if min(jid) < 0:
            raise RobotWorldError(
                "robot.py: the scene lacks Panda joints; build it with build_scene_spec"
            )
        self._ids["qadr"] = np.array([m.jnt_qposadr[j] for j in jid])
        self._ids["dadr"] = np.array([m.jnt_dofadr[j] for j in jid])
        act = {m.actuator(i).trnid[0]: i for i in range(m.nu)}
        self._ids["act"] = np.array([act[j] for j in jid])
        self._ids["tcp"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "panda/tcp")
        self._ids["cam"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "robot_camera")
        robot_bodies = [i for i in range(m.nbody) if m.body(i).name.startswith("panda0_")]
        self._ids["robot_bodies"] = np.array(robot_bodies)
        self._ids["spatula"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "spatula")

    @property
    def arm_qpos_adr(self) -> np.ndarray:
        """qpos addresses of the 7 arm joints then the 2 fingers (9,)."""
        return self._ids["qadr"]

    @property
    def actuator_ids(self) -> np.ndarray:
        """Actuator ids of the 7 arm joints then the 2 fingers (9,)."""
        return self._ids["act"]

    @property
    def robot_body_ids(self) -> np.ndarray:
        """Body ids of the Panda's links, hand and fingers."""
        return self._ids["robot_bodies"]

    @property
    def spatula_body_id(self) -> int:
        """The spatula's body id, or -1 when the scene has none."""
        return int(self._ids["spatula"])

    # -- state -------------------------------------------------------------------------------

    def set_robot(self, q_arm: np.ndarray, fingers: float) -> None:
        """Set arm joints (7,) and both fingers (m) in qpos and as actuator targets; zero velocities."""
        q = np.concatenate([np.asarray(q_arm, float), [fingers, fingers]])
        self.data.qpos[self.arm_qpos_adr] = q
        self.data.qvel[self._ids["dadr"]] = 0.0
        self.data.ctrl[self.actuator_ids] = q

    def reset(self) -> None:
        """Robot at home (fingers open, or closed on the spatula), object in its initial state."""
        self._check_live()
        mujoco.mj_resetData(self.model, self.data)
        obj.apply_state(self.model, self.data, self.info, self.layout.initial_state)
        holding = self.spatula_body_id >= 0
        self.set_robot(np.array(HOME_Q), SPATULA_HALF_THICKNESS if holding else FINGER_OPEN)
        mujoco.mj_forward(self.model, self.data)
        if holding:
            self._place_spatula()
            self.data.ctrl[self.actuator_ids[7:]] = 0.0  # squeeze
            mujoco.mj_forward(self.model, self.data)

    def _place_spatula(self) -> None:
        p, r = self.tcp_pose()
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "spatula/free")
        adr = self.model.jnt_qposadr[jid]
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, r.ravel())
        self.data.qpos[adr : adr + 3] = p
        self.data.qpos[adr + 3 : adr + 7] = q

    def arm_q(self) -> np.ndarray:
        """Current arm joint values (7,)."""
        return self.data.qpos[self.arm_qpos_adr[:7]].copy()

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) in the base frame."""
        i = self._ids["tcp"]
        return self.data.site_xpos[i].copy(), self.data.site_xmat[i].reshape(3, 3).copy()

    def object_state(self) -> obj.ObjectState:
        """The object's current state (joint values, free-body poses)."""
        return obj.read_state(self.model, self.data, self.info)

    def set_goal_state(self) -> None:
        """Put the object in its goal state and stow the robot (for goal images); call :meth:`reset` after."""
        self.set_robot(np.array(STOW_Q), FINGER_OPEN)
        if self.layout.goal_state:
            obj.apply_state(self.model, self.data, self.info, self.layout.goal_state)
        dx, dy = self.layout.goal_offset
        for role in self.info.free_bodies:
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self.info.bodies[role])
            adr = self.model.jnt_qposadr[self.model.body_jntadr[bid]]
            self.data.qpos[adr : adr + 2] += (dx, dy)
        if self.spatula_body_id >= 0:
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "spatula/free")
            self.data.qpos[self.model.jnt_qposadr[jid] + 2] = -0.5  # under the table, out of view
        mujoco.mj_forward(self.model, self.data)

    # -- camera ------------------------------------------------------------------------------

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of rendered images."""
        return (self.params.width, self.params.height)

    def camera_intrinsics(self) -> np.ndarray:
        """The true K (3, 3): ``f = (H/2)/tan(fovy/2)``, ``c = ((W−1)/2, (H−1)/2)``."""
        w, h = self.image_size
        f = (h / 2) / np.tan(np.deg2rad(self.model.cam_fovy[self._ids["cam"]]) / 2)
        return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])

    def camera_to_base(self) -> np.ndarray:
        """The true OpenCV camera-to-base transform (4, 4)."""
        i = self._ids["cam"]
        t = np.eye(4)
        t[:3, :3] = self.data.cam_xmat[i].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        t[:3, 3] = self.data.cam_xpos[i]
        return t

    def renderer(self) -> mujoco.Renderer:
        """The offscreen renderer of this scene's model (made once; headless: MUJOCO_GL=egl)."""
        c = self._compiled
        if c.renderer is None:
            c.renderer = rendering.make_renderer(self.model, self.params.height, self.params.width)
        return c.renderer

    def step(self, n: int = 1) -> None:
        """Advance the physics ``n`` steps."""
        self._check_live()
        mujoco.mj_step(self.model, self.data, nstep=n)

    def render_rgb(self) -> np.ndarray:
        """RGB (H, W, 3) uint8 from ``robot_camera`` (one render pass: what a trial clip needs)."""
        self._check_live()
        return rendering.render_rgb(self.renderer(), self.data, "robot_camera")

    def render_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and metric z-depth (H, W) float32 from ``robot_camera`` (one pass)."""
        self._check_live()
        return rendering.render_rgbd(self.renderer(), self.data, "robot_camera")

    def render_goal_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB-D of the same scene with the object in its goal state and the robot stowed; restores the state."""
        qpos, qvel, ctrl = self.data.qpos.copy(), self.data.qvel.copy(), self.data.ctrl.copy()
        self.set_goal_state()
        out = self.render_rgbd()
        self.data.qpos[:], self.data.qvel[:], self.data.ctrl[:] = qpos, qvel, ctrl
        mujoco.mj_forward(self.model, self.data)
        return out
