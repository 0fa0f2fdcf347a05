"""Build any object kind into a spec, and read or set its state: the library's entry points."""

from __future__ import annotations

from typing import Any, Literal

import mujoco
import numpy as np

from palmcast.world.objects.bowl import BowlParams, build_bowl
from palmcast.world.objects.builder import Builder
from palmcast.world.objects.common import ObjectError, ObjectInfo, ObjectState, Placement
from palmcast.world.objects.door import DoorParams, build_door
from palmcast.world.objects.drawers import DrawersParams, build_drawers
from palmcast.world.objects.toaster import ToasterParams, build_toaster
from palmcast.world.objects.veggies import VeggiesParams, build_veggies

__all__ = [
    "OBJECT_KINDS",
    "ObjectKind",
    "ObjectParams",
    "apply_state",
    "build_object",
    "default_params",
    "joint_axis_world",
    "read_state",
    "site_frame",
]

ObjectKind = Literal["drawers", "door", "toaster", "bowl", "veggies"]
OBJECT_KINDS: tuple[str, ...] = ("drawers", "door", "toaster", "bowl", "veggies")
ObjectParams = DrawersParams | DoorParams | ToasterParams | BowlParams | VeggiesParams
# kind -> (its parameters, its builder)
_KINDS: dict[str, tuple[type, Any]] = {
    "drawers": (DrawersParams, build_drawers),
    "door": (DoorParams, build_door),
    "toaster": (ToasterParams, build_toaster),
    "bowl": (BowlParams, build_bowl),
    "veggies": (VeggiesParams, build_veggies),
}


def default_params(kind: str) -> ObjectParams:
    """Default parameters of an object kind."""
    _check_kind(kind)
    return _KINDS[kind][0]()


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
        raise ObjectError(f"object name {name!r} must be non-empty and contain no '/'")
    param_type, build = _KINDS[kind]
    params = params if params is not None else default_params(kind)
    if not isinstance(params, param_type):
        raise ObjectError(f"{kind} needs {param_type.__name__}, got {type(params).__name__}")
    b = Builder(spec, name)
    build(b, placement, params)
    init = _check_state(kind, name, b.ranges, state or {})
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
    _check_state(info.kind, info.name, info.joint_ranges, state)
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
        raise ObjectError(f"{info.name} has no articulation {role!r}; valid: {sorted(info.joint_ranges)}")
    jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, info.joints[role])
    return data.xanchor[jid].copy(), data.xaxis[jid].copy()


def site_frame(
    model: mujoco.MjModel, data: mujoco.MjData, info: ObjectInfo, role: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), rotation (3, 3))`` of a named site in world coordinates."""
    if role not in info.sites:
        raise ObjectError(f"{info.name} has no site {role!r}; valid: {sorted(info.sites)}")
    sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, info.sites[role])
    return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()


def _check_kind(kind: str) -> None:
    if kind not in _KINDS:
        raise ObjectError(f"unknown object kind {kind!r}; valid: {', '.join(OBJECT_KINDS)}")


def _check_state(
    kind: str, name: str, ranges: dict[str, tuple[float, float]], state: dict[str, float]
) -> dict[str, float]:
    out: dict[str, float] = {}
    for role, value in state.items():
        if role not in ranges:
            raise ObjectError(
                f"{kind} {name!r} has no articulation {role!r}; valid: {sorted(ranges) or 'none'}"
            )
        lo, hi = ranges[role]
        if not lo - 1e-9 <= float(value) <= hi + 1e-9:
            raise ObjectError(f"{name}/{role}={value} outside its range [{lo}, {hi}]")
        out[role] = float(value)
    return out


def _id(model: mujoco.MjModel, obj: Any, name: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise ObjectError(f"{name!r} is not in this model (was the object built into it?)")
    return int(i)
