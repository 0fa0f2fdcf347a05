"""``drawers``: a cabinet with two stacked drawers on slide joints (roles ``top``, ``bottom``)."""

from __future__ import annotations

from dataclasses import dataclass, field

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

__all__ = ["DrawersParams", "build_drawers"]


@dataclass(frozen=True)
class DrawersParams:
    """A cabinet with two stacked drawers; sizes in metres."""

    width: float = 0.40
    depth: float = 0.36
    drawer_height: float = 0.13
    wall: float = 0.012
    travel: float = 0.24
    carcass: Finish = Finish((0.80, 0.74, 0.62, 1.0))
    front: Finish = Finish((0.62, 0.45, 0.30, 1.0))
    handle: Handle = Handle()
    dynamics: JointDynamics = field(default_factory=JointDynamics)

    def __post_init__(self) -> None:
        check_positive(self, ("width", "depth", "drawer_height", "wall", "travel"))
        if self.travel >= self.depth - 2 * self.wall:
            raise ObjectError(
                f"DrawersParams.travel={self.travel} must be below depth − 2·wall "
                f"= {self.depth - 2 * self.wall:.3f}"
            )


def build_drawers(b: Builder, pl: Placement, p: DrawersParams) -> None:
    """The carcass (body ``base``) and two drawers (bodies ``top_drawer``, ``bottom_drawer``)."""
    t, w, d, hd = p.wall, p.width, p.depth, p.drawer_height
    height = 2 * hd + 3 * t
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    open_box(b, base, "carcass", w, d, height, t, 0.0, p.carcass.rgba, p.carcass.material)
    panel_box(
        b,
        base,
        "divider",
        (-w / 2 + t, -d / 2, hd + t),
        (w / 2 - t, d / 2 - t, hd + 2 * t),
        p.carcass.rgba,
        p.carcass.material,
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
        panel_box(
            b,
            drawer,
            f"{level}_front",
            (-w / 2 + t / 2, y_front - t, -hd / 2 - t / 2 + gap),
            (w / 2 - t / 2, y_front, hd / 2 + t / 2 - gap),
            p.front.rgba,
            p.front.material,
        )
        # the tray takes the carcass colour, never its material
        panel_box(
            b,
            drawer,
            f"{level}_tray_bottom",
            (-iw / 2, y_front, -ih / 2),
            (iw / 2, y_back, -ih / 2 + t / 2),
            p.carcass.rgba,
        )
        panel_box(
            b,
            drawer,
            f"{level}_tray_left",
            (-iw / 2, y_front, -ih / 2),
            (-iw / 2 + t / 2, y_back, ih / 2 - 0.02),
            p.carcass.rgba,
        )
        panel_box(
            b,
            drawer,
            f"{level}_tray_right",
            (iw / 2 - t / 2, y_front, -ih / 2),
            (iw / 2, y_back, ih / 2 - 0.02),
            p.carcass.rgba,
        )
        panel_box(
            b,
            drawer,
            f"{level}_tray_back",
            (-iw / 2, y_back - t / 2, -ih / 2),
            (iw / 2, y_back, ih / 2 - 0.02),
            p.carcass.rgba,
        )
        add_handle(b, drawer, f"{level}_handle", p.handle, np.array([0.0, y_front - t, 0.0]))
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
