"""The shared builder: adds named, prefixed elements to an MjSpec and remembers them by role.

Every object module builds through :class:`Builder` (bodies, geoms, sites, joints,
contact excludes) and the box helpers here, so the naming rule (``<instance>/<role>``),
the collision groups and the joint conventions live in one place.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from palmcast.world.objects.common import RGBA, JointDynamics

__all__ = ["BOX", "CAPSULE", "CYLINDER", "QUAT_FRONT", "SPHERE", "Builder", "open_box", "panel_box", "quat_mul"]

BOX = mujoco.mjtGeom.mjGEOM_BOX
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
# Site orientation for a handle on a front face (outward normal −y): site x = +x, z = −y, y = +z.
QUAT_FRONT = (np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0)


class Builder:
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


def panel_box(
    b: Builder,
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
        BOX,
        (hi_a - lo_a) / 2,
        (hi_a + lo_a) / 2,
        rgba,
        material=material,
        collide=collide,
    )


def open_box(
    b: Builder,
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
    panel_box(b, body, f"{prefix}_bottom", (-x, -y, z0), (x, y, z0 + t), rgba, material)
    if top:
        panel_box(b, body, f"{prefix}_top", (-x, -y, z0 + h - t), (x, y, z0 + h), rgba, material)
    panel_box(b, body, f"{prefix}_left", (-x, -y, z0 + t), (-x + t, y, z0 + h - t), rgba, material)
    panel_box(b, body, f"{prefix}_right", (x - t, -y, z0 + t), (x, y, z0 + h - t), rgba, material)
    panel_box(
        b, body, f"{prefix}_back", (-x + t, y - t, z0 + t), (x - t, y, z0 + h - t), rgba, material
    )
    if not front_open:
        panel_box(
            b,
            body,
            f"{prefix}_front",
            (-x + t, -y, z0 + t),
            (x - t, -y + t, z0 + h - t),
            rgba,
            material,
        )


def quat_mul(a: Any, b: Any) -> tuple[float, float, float, float]:
    """Hamilton product ``a ⊗ b`` of ``(w, x, y, z)`` quaternions."""
    w1, x1, y1, z1 = (float(v) for v in a)
    w2, x2, y2, z2 = (float(v) for v in b)
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )
