"""``toaster``: a toaster oven whose front door opens on a horizontal hinge at its bottom edge (role ``hinge``)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from palmcast.world.objects.builder import BOX, CYLINDER, QUAT_FRONT, Builder, open_box, panel_box
from palmcast.world.objects.common import (
    Finish,
    JointDynamics,
    ObjectError,
    Placement,
    check_positive,
)
from palmcast.world.objects.handle import Handle, add_handle

__all__ = ["ToasterParams", "build_toaster"]


@dataclass(frozen=True)
class ToasterParams:
    """A toaster oven: a box with a front door hinged at its bottom edge and a side control panel."""

    width: float = 0.38
    depth: float = 0.28
    height: float = 0.23
    wall: float = 0.010
    panel_width: float = 0.09
    max_angle: float = 1.45
    body: Finish = Finish((0.20, 0.20, 0.22, 1.0))
    door: Finish = Finish((0.55, 0.56, 0.58, 1.0))
    window: Finish = Finish((0.08, 0.07, 0.06, 1.0))
    handle: Handle = Handle(length=0.16, rgba=(0.85, 0.85, 0.88, 1.0))
    # more friction than the others: the door's own weight must not swing it open
    door_mass: float = 0.5
    # ``None``: a spring that balances the door's weight (k = m·g·h/2, as real toaster
    # doors have), so friction alone holds it at any angle
    dynamics: JointDynamics | None = None

    def __post_init__(self) -> None:
        check_positive(self, ("width", "depth", "height", "wall", "panel_width", "max_angle", "door_mass"))
        if self.panel_width >= self.width / 2:
            raise ObjectError(f"ToasterParams.panel_width={self.panel_width} must be below width/2")


def build_toaster(b: Builder, pl: Placement, p: ToasterParams) -> None:
    """The shell on four feet with a control panel (body ``base``) and the door (body ``door``)."""
    t, w, d, h, pw = p.wall, p.width, p.depth, p.height, p.panel_width
    feet = 0.012
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    for k, (fx, fy) in enumerate(((-1, -1), (1, -1), (-1, 1), (1, 1))):
        b.geom(
            base,
            f"foot{k}",
            CYLINDER,
            (0.012, feet / 2),
            (fx * (w / 2 - 0.03), fy * (d / 2 - 0.03), feet / 2),
            (0.05, 0.05, 0.05, 1.0),
        )
    open_box(b, base, "shell", w, d, h, t, feet, p.body.rgba, p.body.material)
    # control panel closes the right part of the front; knobs on it
    panel_box(
        b,
        base,
        "panel",
        (w / 2 - pw, -d / 2, feet + t),
        (w / 2 - t, -d / 2 + t, feet + h - t),
        p.body.rgba,
        p.body.material,
    )
    panel_box(  # inside: the body's colour, not its material
        b,
        base,
        "divider",
        (w / 2 - pw - t, -d / 2, feet + t),
        (w / 2 - pw, d / 2 - t, feet + h - t),
        p.body.rgba,
    )
    panel_box(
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
            CYLINDER,
            (0.016, 0.008),
            (w / 2 - pw / 2 - t / 2, -d / 2 - 0.008, zc),
            (0.9, 0.9, 0.9, 1.0),
            QUAT_FRONT,
        )
    door_w = w - pw - t
    hinge = np.array([-w / 2 + door_w / 2, -d / 2 - t / 2, feet + 0.004])
    door = b.body(base, "door", hinge)
    dh = h - 0.008
    b.geom(
        door,
        "door_frame",
        BOX,
        (door_w / 2, t / 2, dh / 2),
        (0.0, 0.0, dh / 2),
        p.door.rgba,
        material=p.door.material,
        mass=p.door_mass,
    )
    panel_box(
        b,
        door,
        "window",
        (-door_w / 2 + 0.025, -t / 2 - 0.001, 0.03),
        (door_w / 2 - 0.025, -t / 2, dh - 0.045),
        p.window.rgba,
        p.window.material,
        collide=False,
    )
    add_handle(b, door, "handle", p.handle, np.array([0.0, -t / 2, dh - 0.022]))
    dyn = p.dynamics or JointDynamics(frictionloss=1.0, stiffness=p.door_mass * 9.81 * dh / 2)
    b.joint(door, "hinge", mujoco.mjtJoint.mjJNT_HINGE, (1.0, 0.0, 0.0), (0.0, p.max_angle), dyn)
    b.exclude("base", "door")
