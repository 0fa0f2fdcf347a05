"""The one object library both worlds use: the paper's five manipulated objects, built into an MjSpec.

Kinds (``OBJECT_KINDS``): ``drawers`` (a stack of two drawers on slide joints),
``door`` (a cabinet door on a vertical hinge), ``toaster`` (a toaster oven whose
front opens on a horizontal hinge at its bottom edge), ``bowl`` (a free bowl
holding fruit) and ``veggies`` (a chopping board with free vegetable pieces).
Nothing here knows who manipulates the objects (human hand or robot).

**Object frame.** An object is placed by a :class:`Placement` ``(x, y, z, yaw)``:
its local origin is the centre of its footprint on the support surface at height
``z``; local ``+z`` is up; its *front* (where drawers pull out, doors and the
toaster open, and the bowl's grasp site sits) faces local ``-y``; ``yaw`` rotates
the local frame about world ``+z``. So an object with ``yaw = θ`` faces world
direction ``(sin θ, −cos θ, 0)``.

**Names.** Every element is prefixed with the instance name and a slash, e.g.
``drawers/top_slide``. :class:`ObjectInfo` lists the joints, bodies, sites and
geoms one call created, so callers never build names by hand.

**Joints.** All articulations are limited, damped and signed so that ``0`` is
closed and the upper limit is fully open:

================  =====================  ======  =========================
kind              joint (role)           type    axis in the object frame
================  =====================  ======  =========================
drawers           ``top``, ``bottom``    slide   ``(0, −1, 0)`` (outwards)
door              ``hinge``              hinge   ``(0, 0, ∓1)`` (hinge left/right)
toaster           ``hinge``              hinge   ``(1, 0, 0)`` (top falls outwards)
bowl              ``free``               free    –
veggies           ``piece0..N−1``        free    –
================  =====================  ======  =========================

**Sites** (role -> site): drawers ``top_handle``, ``bottom_handle``; door and
toaster ``handle``; bowl ``grasp`` (rim, front side) and ``centre``; veggies
``board`` (board top centre) and ``piece<i>``. Handle sites are oriented with
site ``x`` along the handle bar, site ``z`` the outward normal of the surface the
handle sits on (so ``−z`` is the direction of approach, and pulling along ``+z``
opens a drawer). They move with the part they belong to.

**Contacts.** Each moving part has contact excludes with its carcass (and the
two drawers with each other), or articulated boxes would rest in dozens of
contacts. Collision geoms are in ``contype = conaffinity = 1``; purely visual
geoms (bowl mesh, decor) have ``contype = conaffinity = 0`` and geom group 1.

**State.** :func:`read_state` returns an :class:`ObjectState`: joint values for
articulations (drawer slide positions in metres, door/toaster hinge angles in
radians) and free-body poses ``(x, y, z, qw, qx, qy, qz)`` in world coordinates
(bowl, each veggie piece). :func:`apply_state` sets the joint values of a
compiled model (free bodies start where the builder put them).

Use::

    spec = mujoco.MjSpec()
    info = build_object(spec, "drawers", "drawers", Placement(0.5, 0.0, 0.0, 0.0),
                        DrawersParams(), {"top": 0.1})
    model = spec.compile(); data = mujoco.MjData(model)
    apply_state(model, data, info, info.initial_state); mujoco.mj_forward(model, data)
    read_state(model, data, info).joints["top"]   # 0.1
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from palmcast.errors import PalmcastError

__all__ = [
    "OBJECT_KINDS",
    "BowlParams",
    "DoorParams",
    "DrawersParams",
    "ObjectError",
    "ObjectInfo",
    "ObjectState",
    "Placement",
    "ToasterParams",
    "VeggiesParams",
    "WorldError",
    "apply_state",
    "build_object",
    "default_params",
    "joint_axis_world",
    "read_state",
    "site_frame",
]

ObjectKind = Literal["drawers", "door", "toaster", "bowl", "veggies"]
OBJECT_KINDS: tuple[str, ...] = ("drawers", "door", "toaster", "bowl", "veggies")
HandleShape = Literal["bar", "knob"]
HANDLE_SHAPES: tuple[str, ...] = ("bar", "knob")

RGBA = tuple[float, float, float, float]

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
_SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
_ELLIPSOID = mujoco.mjtGeom.mjGEOM_ELLIPSOID
# Site orientation for a handle on a front face (outward normal −y): site x = +x, z = −y, y = +z.
_QUAT_FRONT = (np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0)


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
class DrawersParams:
    """A cabinet with two stacked drawers; sizes in metres."""

    width: float = 0.40
    depth: float = 0.36
    drawer_height: float = 0.13
    wall: float = 0.012
    travel: float = 0.24
    carcass_rgba: RGBA = (0.80, 0.74, 0.62, 1.0)
    front_rgba: RGBA = (0.62, 0.45, 0.30, 1.0)
    handle_rgba: RGBA = (0.75, 0.75, 0.78, 1.0)
    handle_shape: HandleShape = "bar"
    handle_length: float = 0.12
    carcass_material: str | None = None
    front_material: str | None = None
    dynamics: JointDynamics = field(default_factory=JointDynamics)

    def __post_init__(self) -> None:
        _check_handle(self.handle_shape)
        _check_positive(
            self, ("width", "depth", "drawer_height", "wall", "travel", "handle_length")
        )
        if self.travel >= self.depth - 2 * self.wall:
            raise ObjectError(
                f"objects.py: DrawersParams.travel={self.travel} must be below depth − 2·wall "
                f"= {self.depth - 2 * self.wall:.3f}"
            )


@dataclass(frozen=True)
class DoorParams:
    """A cabinet with one door on a vertical hinge at its left or right front edge."""

    width: float = 0.38
    depth: float = 0.34
    height: float = 0.46
    wall: float = 0.014
    hinge_side: Literal["left", "right"] = "left"
    max_angle: float = 1.75
    carcass_rgba: RGBA = (0.85, 0.85, 0.82, 1.0)
    door_rgba: RGBA = (0.35, 0.50, 0.62, 1.0)
    handle_rgba: RGBA = (0.70, 0.70, 0.72, 1.0)
    handle_shape: HandleShape = "bar"
    handle_length: float = 0.12
    carcass_material: str | None = None
    door_material: str | None = None
    dynamics: JointDynamics = field(default_factory=JointDynamics)

    def __post_init__(self) -> None:
        _check_handle(self.handle_shape)
        _check_positive(self, ("width", "depth", "height", "wall", "max_angle", "handle_length"))
        if self.hinge_side not in ("left", "right"):
            raise ObjectError(
                f"objects.py: DoorParams.hinge_side={self.hinge_side!r}; valid: 'left', 'right'"
            )


@dataclass(frozen=True)
class ToasterParams:
    """A toaster oven: a box with a front door hinged at its bottom edge and a side control panel."""

    width: float = 0.38
    depth: float = 0.28
    height: float = 0.23
    wall: float = 0.010
    panel_width: float = 0.09
    max_angle: float = 1.45
    body_rgba: RGBA = (0.20, 0.20, 0.22, 1.0)
    door_rgba: RGBA = (0.55, 0.56, 0.58, 1.0)
    window_rgba: RGBA = (0.08, 0.07, 0.06, 1.0)
    handle_rgba: RGBA = (0.85, 0.85, 0.88, 1.0)
    handle_shape: HandleShape = "bar"
    handle_length: float = 0.16
    body_material: str | None = None
    # more friction than the others: the door's own weight must not swing it open
    door_mass: float = 0.5
    # ``None``: a spring that balances the door's weight (k = m·g·h/2, as real toaster
    # doors have), so friction alone holds it at any angle
    dynamics: JointDynamics | None = None

    def __post_init__(self) -> None:
        _check_handle(self.handle_shape)
        _check_positive(
            self,
            (
                "width",
                "depth",
                "height",
                "wall",
                "panel_width",
                "max_angle",
                "handle_length",
                "door_mass",
            ),
        )
        if self.panel_width >= self.width / 2:
            raise ObjectError(
                f"objects.py: ToasterParams.panel_width={self.panel_width} must be below width/2"
            )


@dataclass(frozen=True)
class BowlParams:
    """A free bowl (surface of revolution, visual mesh + primitive collision ring) with fruit in it."""

    radius: float = 0.085
    height: float = 0.065
    wall: float = 0.006
    mass: float = 0.35
    rgba: RGBA = (0.90, 0.88, 0.80, 1.0)
    n_fruit: int = 3
    fruit_radius: float = 0.028
    fruit_rgba: tuple[RGBA, ...] = (
        (0.80, 0.12, 0.10, 1.0),
        (0.95, 0.55, 0.10, 1.0),
        (0.55, 0.75, 0.20, 1.0),
    )
    material: str | None = None

    def __post_init__(self) -> None:
        _check_positive(self, ("radius", "height", "wall", "mass", "fruit_radius"))
        if not 0 <= self.n_fruit <= 6:
            raise ObjectError(f"objects.py: BowlParams.n_fruit={self.n_fruit}; valid: 0..6")
        if not self.fruit_rgba:
            raise ObjectError("objects.py: BowlParams.fruit_rgba must hold at least one colour")


@dataclass(frozen=True)
class VeggiesParams:
    """A chopping board with ``n_pieces`` free vegetable pieces (small boxes and cylinders) on it."""

    board_size: tuple[float, float] = (0.34, 0.24)
    board_thickness: float = 0.018
    board_rgba: RGBA = (0.78, 0.60, 0.38, 1.0)
    board_material: str | None = None
    n_pieces: int = 5
    piece_size: float = 0.018
    piece_mass: float = 0.01
    piece_rgba: tuple[RGBA, ...] = (
        (0.95, 0.45, 0.08, 1.0),
        (0.30, 0.65, 0.15, 1.0),
        (0.85, 0.15, 0.12, 1.0),
        (0.95, 0.85, 0.25, 1.0),
    )
    spread: float = 0.05  # half-extent (m) of the cluster the pieces are laid out in

    def __post_init__(self) -> None:
        _check_positive(self, ("board_thickness", "piece_size", "piece_mass", "spread"))
        if not 1 <= self.n_pieces <= 16:
            raise ObjectError(f"objects.py: VeggiesParams.n_pieces={self.n_pieces}; valid: 1..16")
        if not self.piece_rgba:
            raise ObjectError("objects.py: VeggiesParams.piece_rgba must hold at least one colour")


ObjectParams = DrawersParams | DoorParams | ToasterParams | BowlParams | VeggiesParams
_PARAM_TYPES: dict[str, type] = {
    "drawers": DrawersParams,
    "door": DoorParams,
    "toaster": ToasterParams,
    "bowl": BowlParams,
    "veggies": VeggiesParams,
}


@dataclass(frozen=True)
class ObjectInfo:
    """What :func:`build_object` created, by role.

    - ``joints``: role -> joint name (``top``/``bottom``; ``hinge``; ``free``; ``piece<i>``).
    - ``bodies``: role -> body name (``base`` for the static carcass/board, moving parts by role).
    - ``sites``: role -> site name (see the module docstring).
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


def default_params(kind: str) -> ObjectParams:
    """Default parameters of an object kind."""
    _check_kind(kind)
    return _PARAM_TYPES[kind]()


def build_object(
    spec: mujoco.MjSpec,
    kind: str,
    name: str,
    placement: Placement,
    params: ObjectParams | None = None,
    state: dict[str, float] | None = None,
) -> ObjectInfo:
    """Add one object of ``kind`` named ``name`` to ``spec`` at ``placement``.

    ``state`` gives initial joint values by role (e.g. ``{"top": 0.1}``); they are
    checked against the joint ranges and stored in ``ObjectInfo.initial_state``
    for :func:`apply_state` after compiling (MjSpec has no per-joint initial value).
    """
    _check_kind(kind)
    if not name or "/" in name:
        raise ObjectError(f"objects.py: object name {name!r} must be non-empty and contain no '/'")
    params = params if params is not None else default_params(kind)
    if not isinstance(params, _PARAM_TYPES[kind]):
        raise ObjectError(
            f"objects.py: {kind} needs {_PARAM_TYPES[kind].__name__}, got {type(params).__name__}"
        )
    b = _Builder(spec, name)
    builders = {
        "drawers": _build_drawers,
        "door": _build_door,
        "toaster": _build_toaster,
        "bowl": _build_bowl,
        "veggies": _build_veggies,
    }
    builders[kind](b, placement, params)
    init = _check_state(kind, name, b, state or {})
    return ObjectInfo(
        kind=kind,
        name=name,
        placement=placement,
        joints=dict(b.joints),
        bodies=dict(b.bodies),
        sites=dict(b.sites),
        geoms=tuple(b.geoms),
        joint_axes=dict(b.axes),
        joint_ranges=dict(b.ranges),
        free_bodies=tuple(b.free),
        initial_state=init,
        params=params,
    )


def apply_state(
    model: mujoco.MjModel, data: mujoco.MjData, info: ObjectInfo, state: dict[str, float]
) -> None:
    """Set articulation values (role -> m or rad) in ``data.qpos``; call ``mj_forward`` afterwards."""
    _check_state(info.kind, info.name, None, state, info.joint_ranges)
    for role, value in state.items():
        jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, info.joints[role])
        data.qpos[model.jnt_qposadr[jid]] = value
        data.qvel[model.jnt_dofadr[jid]] = 0.0


def read_state(model: mujoco.MjModel, data: mujoco.MjData, info: ObjectInfo) -> ObjectState:
    """The object's current state from ``(model, data)`` (after ``mj_forward``/``mj_step``)."""
    joints: dict[str, float] = {}
    for role in info.joint_ranges:
        jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, info.joints[role])
        joints[role] = float(data.qpos[model.jnt_qposadr[jid]])
    poses: dict[str, np.ndarray] = {}
    for role in info.free_bodies:
        bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, info.bodies[role])
        poses[role] = np.concatenate([data.xpos[bid], data.xquat[bid]]).astype(float)
    return ObjectState(info.kind, info.name, joints, poses)


def joint_axis_world(
    model: mujoco.MjModel, data: mujoco.MjData, info: ObjectInfo, role: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(anchor, axis)`` of an articulation in world coordinates, each (3,)."""
    if role not in info.joint_ranges:
        raise ObjectError(
            f"objects.py: {info.name} has no articulation {role!r}; valid: {sorted(info.joint_ranges)}"
        )
    jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, info.joints[role])
    return data.xanchor[jid].copy(), data.xaxis[jid].copy()


def site_frame(
    model: mujoco.MjModel, data: mujoco.MjData, info: ObjectInfo, role: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), rotation (3, 3))`` of a named site in world coordinates."""
    if role not in info.sites:
        raise ObjectError(
            f"objects.py: {info.name} has no site {role!r}; valid: {sorted(info.sites)}"
        )
    sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, info.sites[role])
    return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()


def tilt_angle(pose: np.ndarray) -> float:
    """Angle (rad) between a free body's local +z and world +z, from a (7,) pose ``(x, y, z, qw, qx, qy, qz)``."""
    _, qx, qy, _ = (float(v) for v in pose[3:7])
    # z-component of the rotated unit z: 1 − 2(qx² + qy²)
    return float(np.arccos(np.clip(1.0 - 2.0 * (qx * qx + qy * qy), -1.0, 1.0)))


__all__ += ["JointDynamics", "tilt_angle", "HANDLE_SHAPES"]


# --------------------------------------------------------------------------------------------
# Builders


class _Builder:
    """Adds named, prefixed elements to a spec and remembers them by role."""

    def __init__(self, spec: mujoco.MjSpec, name: str) -> None:
        self.spec = spec
        self.name = name
        self.joints: dict[str, str] = {}
        self.bodies: dict[str, str] = {}
        self.sites: dict[str, str] = {}
        self.geoms: list[str] = []
        self.axes: dict[str, tuple[float, float, float]] = {}
        self.ranges: dict[str, tuple[float, float]] = {}
        self.free: list[str] = []

    def n(self, role: str) -> str:
        return f"{self.name}/{role}"

    def body(self, parent: Any, role: str, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0)) -> Any:
        body = parent.add_body(
            name=self.n(role), pos=list(map(float, pos)), quat=list(map(float, quat))
        )
        self.bodies[role] = self.n(role)
        return body

    def geom(
        self,
        body: Any,
        role: str,
        gtype: Any,
        size: Any,
        pos: Any = (0.0, 0.0, 0.0),
        rgba: RGBA = (0.5, 0.5, 0.5, 1.0),
        quat: Any = (1.0, 0.0, 0.0, 0.0),
        material: str | None = None,
        collide: bool = True,
        mass: float | None = None,
        **extra: Any,
    ) -> Any:
        kw: dict[str, Any] = dict(
            name=self.n(role),
            type=gtype,
            size=list(map(float, size)) + [0.0] * (3 - len(size)),
            pos=list(map(float, pos)),
            quat=list(map(float, quat)),
            rgba=list(map(float, rgba)),
            contype=1 if collide else 0,
            conaffinity=1 if collide else 0,
            group=0 if collide else 1,
        )
        if material:
            kw["material"] = material
        if mass is not None:
            kw["mass"] = float(mass)
        kw.update(extra)
        g = body.add_geom(**kw)
        self.geoms.append(self.n(role))
        return g

    def site(self, body: Any, role: str, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0)) -> None:
        body.add_site(
            name=self.n(role),
            pos=list(map(float, pos)),
            quat=list(map(float, quat)),
            size=[0.006, 0.006, 0.006],
            rgba=[1.0, 0.0, 1.0, 0.0],
            group=4,
        )
        self.sites[role] = self.n(role)

    def joint(
        self,
        body: Any,
        role: str,
        jtype: Any,
        axis: tuple[float, float, float],
        rng: tuple[float, float],
        dyn: JointDynamics,
        pos: Any = (0.0, 0.0, 0.0),
    ) -> None:
        spec_rng = rng
        if jtype == mujoco.mjtJoint.mjJNT_HINGE and self.spec.compiler.degree:
            spec_rng = (float(np.degrees(rng[0])), float(np.degrees(rng[1])))  # spec reads degrees
        body.add_joint(
            name=self.n(role),
            type=jtype,
            axis=list(axis),
            pos=list(map(float, pos)),
            range=list(spec_rng),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=dyn.damping,
            frictionloss=dyn.frictionloss,
            armature=dyn.armature,
            stiffness=dyn.stiffness,
            springref=0.0,
        )
        self.joints[role] = self.n(role)
        self.axes[role] = axis
        self.ranges[role] = rng

    def free_joint(self, body: Any, body_role: str, joint_role: str) -> None:
        body.add_freejoint(name=self.n(f"{body_role}_free"))
        self.joints[joint_role] = self.n(f"{body_role}_free")
        self.free.append(body_role)

    def exclude(self, role_a: str, role_b: str) -> None:
        self.spec.add_exclude(bodyname1=self.n(role_a), bodyname2=self.n(role_b))

    def handle(
        self,
        body: Any,
        role: str,
        shape: str,
        centre: np.ndarray,
        length: float,
        rgba: RGBA,
        horizontal: bool = True,
    ) -> None:
        """A handle on a front face (outward −y) at ``centre`` (body frame), plus its site.

        ``bar``: a capsule of ``length`` along x (or z when not ``horizontal``) on two
        standoffs 3 cm proud of the face; ``knob``: a cylinder stem and a sphere.
        """
        cx, cy, cz = (float(v) for v in centre)
        proud = 0.03
        if shape == "bar":
            along = (1.0, 0.0, 0.0) if horizontal else (0.0, 0.0, 1.0)
            half = length / 2
            q_bar = (np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0) if horizontal else (1.0, 0.0, 0.0, 0.0)
            self.geom(
                body, f"{role}_bar", _CAPSULE, (0.009, half), (cx, cy - proud, cz), rgba, q_bar
            )
            for k, sgn in enumerate((-1.0, 1.0)):
                off = np.array(along) * sgn * (half - 0.012)
                self.geom(
                    body,
                    f"{role}_post{k}",
                    _CYLINDER,
                    (0.006, proud / 2),
                    (cx + off[0], cy - proud / 2, cz + off[2]),
                    rgba,
                    _QUAT_FRONT,
                )
            site_q = (
                _QUAT_FRONT
                if horizontal
                else _quat_mul(_QUAT_FRONT, (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)))
            )
            self.site(body, role, (cx, cy - proud, cz), site_q)
        else:
            self.geom(
                body,
                f"{role}_stem",
                _CYLINDER,
                (0.007, proud / 2),
                (cx, cy - proud / 2, cz),
                rgba,
                _QUAT_FRONT,
            )
            self.geom(body, f"{role}_knob", _SPHERE, (0.016,), (cx, cy - proud, cz), rgba)
            self.site(body, role, (cx, cy - proud, cz), _QUAT_FRONT)


def _panel_box(
    b: _Builder,
    body: Any,
    role: str,
    lo: Any,
    hi: Any,
    rgba: RGBA,
    material: str | None = None,
    collide: bool = True,
) -> None:
    """An axis-aligned box between corners ``lo`` and ``hi`` (body frame)."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    b.geom(
        body,
        role,
        _BOX,
        (hi_a - lo_a) / 2,
        (hi_a + lo_a) / 2,
        rgba,
        material=material,
        collide=collide,
    )


def _open_box(
    b: _Builder,
    body: Any,
    prefix: str,
    w: float,
    d: float,
    h: float,
    t: float,
    z0: float,
    rgba: RGBA,
    material: str | None,
    front_open: bool = True,
    top: bool = True,
) -> None:
    """Carcass walls of a box ``w × d × h`` standing at ``z0``, front (−y) open."""
    x, y = w / 2, d / 2
    _panel_box(b, body, f"{prefix}_bottom", (-x, -y, z0), (x, y, z0 + t), rgba, material)
    if top:
        _panel_box(b, body, f"{prefix}_top", (-x, -y, z0 + h - t), (x, y, z0 + h), rgba, material)
    _panel_box(b, body, f"{prefix}_left", (-x, -y, z0 + t), (-x + t, y, z0 + h - t), rgba, material)
    _panel_box(b, body, f"{prefix}_right", (x - t, -y, z0 + t), (x, y, z0 + h - t), rgba, material)
    _panel_box(
        b, body, f"{prefix}_back", (-x + t, y - t, z0 + t), (x - t, y, z0 + h - t), rgba, material
    )
    if not front_open:
        _panel_box(
            b,
            body,
            f"{prefix}_front",
            (-x + t, -y, z0 + t),
            (x - t, -y + t, z0 + h - t),
            rgba,
            material,
        )


def _build_drawers(b: _Builder, pl: Placement, p: DrawersParams) -> None:
    t, w, d, hd = p.wall, p.width, p.depth, p.drawer_height
    height = 2 * hd + 3 * t
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    _open_box(b, base, "carcass", w, d, height, t, 0.0, p.carcass_rgba, p.carcass_material)
    _panel_box(
        b,
        base,
        "divider",
        (-w / 2 + t, -d / 2, hd + t),
        (w / 2 - t, d / 2 - t, hd + 2 * t),
        p.carcass_rgba,
        p.carcass_material,
    )
    gap = 0.003
    iw, idp = (
        w - 2 * t - 2 * gap,
        d - t - gap,
    )  # inner drawer width, depth (front flush with the carcass)
    for k, level in enumerate(("bottom", "top")):
        zc = t + k * (hd + t) + hd / 2
        drawer = b.body(base, f"{level}_drawer", (0.0, 0.0, zc))
        ih = hd - 2 * gap
        y_front, y_back = -d / 2, -d / 2 + idp
        # front panel slightly larger than the opening, just proud of the carcass
        _panel_box(
            b,
            drawer,
            f"{level}_front",
            (-w / 2 + t / 2, y_front - t, -hd / 2 - t / 2 + gap),
            (w / 2 - t / 2, y_front, hd / 2 + t / 2 - gap),
            p.front_rgba,
            p.front_material,
        )
        _panel_box(
            b,
            drawer,
            f"{level}_tray_bottom",
            (-iw / 2, y_front, -ih / 2),
            (iw / 2, y_back, -ih / 2 + t / 2),
            p.carcass_rgba,
        )
        _panel_box(
            b,
            drawer,
            f"{level}_tray_left",
            (-iw / 2, y_front, -ih / 2),
            (-iw / 2 + t / 2, y_back, ih / 2 - 0.02),
            p.carcass_rgba,
        )
        _panel_box(
            b,
            drawer,
            f"{level}_tray_right",
            (iw / 2 - t / 2, y_front, -ih / 2),
            (iw / 2, y_back, ih / 2 - 0.02),
            p.carcass_rgba,
        )
        _panel_box(
            b,
            drawer,
            f"{level}_tray_back",
            (-iw / 2, y_back - t / 2, -ih / 2),
            (iw / 2, y_back, ih / 2 - 0.02),
            p.carcass_rgba,
        )
        b.handle(
            drawer,
            f"{level}_handle",
            p.handle_shape,
            np.array([0.0, y_front - t, 0.0]),
            p.handle_length,
            p.handle_rgba,
        )
        b.joint(
            drawer,
            level,
            mujoco.mjtJoint.mjJNT_SLIDE,
            (0.0, -1.0, 0.0),
            (0.0, p.travel),
            p.dynamics,
        )
        b.exclude("base", f"{level}_drawer")
    b.exclude("bottom_drawer", "top_drawer")


def _build_door(b: _Builder, pl: Placement, p: DoorParams) -> None:
    t, w, d, h = p.wall, p.width, p.depth, p.height
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    _open_box(b, base, "carcass", w, d, h, t, 0.0, p.carcass_rgba, p.carcass_material)
    _panel_box(
        b,
        base,
        "shelf",
        (-w / 2 + t, -d / 2 + 0.02, h / 2 - t / 2),
        (w / 2 - t, d / 2 - t, h / 2 + t / 2),
        p.carcass_rgba,
        p.carcass_material,
    )
    sgn = -1.0 if p.hinge_side == "left" else 1.0  # hinge at x = sgn·w/2
    hinge = np.array([sgn * w / 2, -d / 2 - t / 2, 0.0])
    door = b.body(base, "door", hinge)
    # the panel extends from the hinge towards −sgn·x
    x_far = -sgn * (w - 0.004)
    lo = (min(0.0, x_far), -t / 2, 0.004)
    hi = (max(0.0, x_far), t / 2, h - 0.004)
    _panel_box(b, door, "panel", lo, hi, p.door_rgba, p.door_material)
    handle_x = x_far + sgn * 0.045
    b.handle(
        door,
        "handle",
        p.handle_shape,
        np.array([handle_x, -t / 2, 0.55 * h]),
        p.handle_length,
        p.handle_rgba,
        horizontal=False,
    )
    b.joint(
        door, "hinge", mujoco.mjtJoint.mjJNT_HINGE, (0.0, 0.0, sgn), (0.0, p.max_angle), p.dynamics
    )
    b.exclude("base", "door")


def _build_toaster(b: _Builder, pl: Placement, p: ToasterParams) -> None:
    t, w, d, h, pw = p.wall, p.width, p.depth, p.height, p.panel_width
    feet = 0.012
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    for k, (fx, fy) in enumerate(((-1, -1), (1, -1), (-1, 1), (1, 1))):
        b.geom(
            base,
            f"foot{k}",
            _CYLINDER,
            (0.012, feet / 2),
            (fx * (w / 2 - 0.03), fy * (d / 2 - 0.03), feet / 2),
            (0.05, 0.05, 0.05, 1.0),
        )
    _open_box(b, base, "shell", w, d, h, t, feet, p.body_rgba, p.body_material)
    # control panel closes the right part of the front; knobs on it
    _panel_box(
        b,
        base,
        "panel",
        (w / 2 - pw, -d / 2, feet + t),
        (w / 2 - t, -d / 2 + t, feet + h - t),
        p.body_rgba,
        p.body_material,
    )
    _panel_box(
        b,
        base,
        "divider",
        (w / 2 - pw - t, -d / 2, feet + t),
        (w / 2 - pw, d / 2 - t, feet + h - t),
        p.body_rgba,
    )
    _panel_box(
        b,
        base,
        "rack",
        (-w / 2 + t, -d / 2 + 0.03, feet + 0.45 * h),
        (w / 2 - pw - t, d / 2 - t, feet + 0.45 * h + 0.004),
        (0.6, 0.6, 0.6, 1.0),
        collide=False,
    )
    for k in range(2):
        zc = feet + h * (0.70 - 0.38 * k)
        b.geom(
            base,
            f"dial{k}",
            _CYLINDER,
            (0.016, 0.008),
            (w / 2 - pw / 2 - t / 2, -d / 2 - 0.008, zc),
            (0.9, 0.9, 0.9, 1.0),
            _QUAT_FRONT,
        )
    door_w = w - pw - t
    hinge = np.array([-w / 2 + door_w / 2, -d / 2 - t / 2, feet + 0.004])
    door = b.body(base, "door", hinge)
    dh = h - 0.008
    b.geom(
        door,
        "door_frame",
        _BOX,
        (door_w / 2, t / 2, dh / 2),
        (0.0, 0.0, dh / 2),
        p.door_rgba,
        mass=p.door_mass,
    )
    _panel_box(
        b,
        door,
        "window",
        (-door_w / 2 + 0.025, -t / 2 - 0.001, 0.03),
        (door_w / 2 - 0.025, -t / 2, dh - 0.045),
        p.window_rgba,
        collide=False,
    )
    b.handle(
        door,
        "handle",
        p.handle_shape,
        np.array([0.0, -t / 2, dh - 0.022]),
        p.handle_length,
        p.handle_rgba,
    )
    dyn = p.dynamics or JointDynamics(frictionloss=1.0, stiffness=p.door_mass * 9.81 * dh / 2)
    b.joint(door, "hinge", mujoco.mjtJoint.mjJNT_HINGE, (1.0, 0.0, 0.0), (0.0, p.max_angle), dyn)
    b.exclude("base", "door")


def _bowl_mesh(
    radius: float, height: float, wall: float, n: int = 28
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and faces (F, 3) of a thin bowl: a revolved profile ``r(z)``, outer then inner."""
    zs = np.linspace(0.0, 1.0, 7)
    # outer profile: r = r_base + (R − r_base)·sqrt(z)
    r_base = 0.55 * radius
    outer = [(r_base + (radius - r_base) * np.sqrt(z), z * height) for z in zs]
    inner = [
        (max(r - wall, 0.002), max(zz, wall) if i == 0 else zz) for i, (r, zz) in enumerate(outer)
    ][::-1]
    profile = outer + inner  # from bottom outside, up, over the rim, down inside
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    verts = np.array([(r * np.cos(a), r * np.sin(a), z) for r, z in profile for a in ang])
    faces = []
    m = len(profile)
    for i in range(m - 1):
        for j in range(n):
            a, bb = i * n + j, i * n + (j + 1) % n
            c, dd = (i + 1) * n + j, (i + 1) * n + (j + 1) % n
            faces += [(a, bb, dd), (a, dd, c)]
    # caps: bottom outside and bottom inside
    verts = np.vstack([verts, [0.0, 0.0, 0.0], [0.0, 0.0, wall]])
    cb, ci = len(verts) - 2, len(verts) - 1
    for j in range(n):
        faces.append((cb, (j + 1) % n, j))
        last = (m - 1) * n
        faces.append((ci, last + j, last + (j + 1) % n))
    return verts.astype(np.float64), np.array(faces, dtype=np.int32)


def _build_bowl(b: _Builder, pl: Placement, p: BowlParams) -> None:
    body = b.body(b.spec.worldbody, "bowl", (pl.x, pl.y, pl.z + 0.001), pl.quat())
    b.free_joint(body, "bowl", "free")
    verts, faces = _bowl_mesh(p.radius, p.height, p.wall)
    mesh_name = b.n("bowl_mesh")
    b.spec.add_mesh(
        name=mesh_name, uservert=verts.ravel().tolist(), userface=faces.ravel().tolist()
    )
    b.geom(
        body,
        "shell",
        mujoco.mjtGeom.mjGEOM_MESH,
        (0.0,),
        rgba=p.rgba,
        collide=False,
        material=p.material,
        meshname=mesh_name,
    )
    r_base = 0.55 * p.radius
    b.geom(
        body,
        "base_col",
        _CYLINDER,
        (r_base, p.wall / 2),
        (0.0, 0.0, p.wall / 2),
        p.rgba,
        collide=True,
        mass=p.mass * 0.4,
        group=3,
    )
    n_seg = 12
    slope = np.arctan2(p.radius - r_base, p.height)  # wall tilt from vertical
    for k in range(n_seg):
        a = 2 * np.pi * k / n_seg
        rm = (r_base + p.radius) / 2
        pos = (rm * np.cos(a), rm * np.sin(a), p.height / 2)
        # box: thin along radial, tangent half-width, half-height along the wall; tilt outward
        quat = _quat_mul(
            (np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)),
            (np.cos(slope / 2), 0.0, np.sin(slope / 2), 0.0),
        )
        b.geom(
            body,
            f"wall_col{k}",
            _BOX,
            (p.wall / 2, np.pi * rm / n_seg, p.height / 2 / np.cos(slope)),
            pos,
            p.rgba,
            quat,
            collide=True,
            mass=p.mass * 0.6 / n_seg,
            group=3,
        )
    spots = [
        (0.0, 0.0),
        (0.035, 0.02),
        (-0.03, 0.028),
        (0.0, -0.037),
        (0.035, -0.03),
        (-0.035, -0.02),
    ]
    for k in range(p.n_fruit):
        fx, fy = spots[k]
        scale = p.radius / 0.085
        rgba = p.fruit_rgba[k % len(p.fruit_rgba)]
        b.geom(
            body,
            f"fruit{k}",
            _SPHERE,
            (p.fruit_radius,),
            (fx * scale, fy * scale, p.wall + p.fruit_radius * (1.0 + 0.4 * (k >= 3))),
            rgba,
            mass=0.05,
        )
    b.site(body, "centre", (0.0, 0.0, p.height / 2))
    b.site(body, "grasp", (0.0, -p.radius, p.height), _QUAT_FRONT)


def _build_veggies(b: _Builder, pl: Placement, p: VeggiesParams) -> None:
    bw, bd = p.board_size
    th = p.board_thickness
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    _panel_box(
        b,
        base,
        "board",
        (-bw / 2, -bd / 2, 0.0),
        (bw / 2, bd / 2, th),
        p.board_rgba,
        p.board_material,
    )
    b.site(base, "board", (0.0, 0.0, th))
    # pieces on a deterministic jittered grid inside ±spread around the board centre
    n = p.n_pieces
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    for k in range(n):
        i, j = divmod(k, cols)
        lx = (j - (cols - 1) / 2) * (2 * p.spread / max(cols, 1)) + 0.006 * np.sin(3.1 * k)
        ly = (i - (rows - 1) / 2) * (2 * p.spread / max(rows, 1)) + 0.006 * np.cos(2.3 * k)
        s = p.piece_size
        world = pl.to_world(np.array([lx, ly, th + s]))
        yaw = pl.yaw + 0.7 * k
        body = b.body(
            b.spec.worldbody, f"piece{k}", world, (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        )
        b.free_joint(body, f"piece{k}", f"piece{k}")
        rgba = p.piece_rgba[k % len(p.piece_rgba)]
        if k % 2 == 0:
            b.geom(
                body, f"piece{k}_geom", _BOX, (s, s * 0.8, s * 0.9), rgba=rgba, mass=p.piece_mass
            )
        else:
            b.geom(body, f"piece{k}_geom", _CYLINDER, (s, s * 0.9), rgba=rgba, mass=p.piece_mass)
        b.site(body, f"piece{k}", (0.0, 0.0, 0.0))


# --------------------------------------------------------------------------------------------
# Helpers


def _quat_mul(a: Any, b: Any) -> tuple[float, float, float, float]:
    """Hamilton product ``a ⊗ b`` of ``(w, x, y, z)`` quaternions."""
    w1, x1, y1, z1 = (float(v) for v in a)
    w2, x2, y2, z2 = (float(v) for v in b)
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def _check_kind(kind: str) -> None:
    if kind not in _PARAM_TYPES:
        raise ObjectError(
            f"objects.py: unknown object kind {kind!r}; valid: {', '.join(OBJECT_KINDS)}"
        )


def _check_handle(shape: str) -> None:
    if shape not in HANDLE_SHAPES:
        raise ObjectError(f"objects.py: handle_shape={shape!r}; valid: {', '.join(HANDLE_SHAPES)}")


def _check_positive(obj: Any, names: tuple[str, ...]) -> None:
    for n in names:
        v = getattr(obj, n)
        if not v > 0:
            raise ObjectError(f"objects.py: {type(obj).__name__}.{n}={v} must be > 0")


def _check_state(
    kind: str,
    name: str,
    b: _Builder | None,
    state: dict[str, float],
    ranges: dict[str, tuple[float, float]] | None = None,
) -> dict[str, float]:
    ranges = ranges if ranges is not None else (b.ranges if b is not None else {})
    out: dict[str, float] = {}
    for role, value in state.items():
        if role not in ranges:
            raise ObjectError(
                f"objects.py: {kind} {name!r} has no articulation {role!r}; valid: {sorted(ranges) or 'none'}"
            )
        lo, hi = ranges[role]
        if not lo - 1e-9 <= float(value) <= hi + 1e-9:
            raise ObjectError(f"objects.py: {name}/{role}={value} outside its range [{lo}, {hi}]")
        out[role] = float(value)
    return out


def _id(model: mujoco.MjModel, obj: Any, name: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise ObjectError(
            f"objects.py: {name!r} is not in this model (was the object built into it?)"
        )
    return int(i)
