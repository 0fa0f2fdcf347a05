"""``door``: a cabinet with one door on a vertical hinge at its left or right front edge (role ``hinge``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from palmcast.world.objects.builder import Builder, open_box, panel_box
from palmcast.world.objects.common import (
    Finish,
    JointDynamics,
    ObjectError,
    Placement,
    check_positive,
)
from palmcast.world.objects.handle import Handle, add_handle

__all__ = ["DoorParams", "build_door"]


@dataclass(frozen=True)
class DoorParams:
    """A cabinet with one door on a vertical hinge at its left or right front edge."""

    width: float = 0.38
    depth: float = 0.34
    height: float = 0.46
    wall: float = 0.014
    hinge_side: Literal["left", "right"] = "left"
    max_angle: float = 1.75
    carcass: Finish = Finish((0.85, 0.85, 0.82, 1.0))
    door: Finish = Finish((0.35, 0.50, 0.62, 1.0))
    handle: Handle = Handle(rgba=(0.70, 0.70, 0.72, 1.0))
    dynamics: JointDynamics = field(default_factory=JointDynamics)

    def __post_init__(self) -> None:
        check_positive(self, ("width", "depth", "height", "wall", "max_angle"))
        if self.hinge_side not in ("left", "right"):
            raise ObjectError(f"DoorParams.hinge_side={self.hinge_side!r}; valid: 'left', 'right'")


def build_door(b: Builder, pl: Placement, p: DoorParams) -> None:
    """The carcass with a shelf (body ``base``) and the door (body ``door``) on its hinge."""
    t, w, d, h = p.wall, p.width, p.depth, p.height
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    open_box(b, base, "carcass", w, d, h, t, 0.0, p.carcass.rgba, p.carcass.material)
    panel_box(
        b,
        base,
        "shelf",
        (-w / 2 + t, -d / 2 + 0.02, h / 2 - t / 2),
        (w / 2 - t, d / 2 - t, h / 2 + t / 2),
        p.carcass.rgba,
        p.carcass.material,
    )
    sgn = -1.0 if p.hinge_side == "left" else 1.0  # hinge at x = sgn·w/2
    hinge = np.array([sgn * w / 2, -d / 2 - t / 2, 0.0])
    door = b.body(base, "door", hinge)
    # the panel extends from the hinge towards −sgn·x
    x_far = -sgn * (w - 0.004)
    lo = (min(0.0, x_far), -t / 2, 0.004)
    hi = (max(0.0, x_far), t / 2, h - 0.004)
    panel_box(b, door, "panel", lo, hi, p.door.rgba, p.door.material)
    handle_x = x_far + sgn * 0.045
    add_handle(b, door, "handle", p.handle, np.array([handle_x, -t / 2, 0.55 * h]), horizontal=False)
    b.joint(
        door, "hinge", mujoco.mjtJoint.mjJNT_HINGE, (0.0, 0.0, sgn), (0.0, p.max_angle), p.dynamics
    )
    b.exclude("base", "door")
