"""The handle type every front-opening object shares (drawers, door, toaster), and its geometry."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from palmcast.world.objects.builder import CAPSULE, CYLINDER, QUAT_FRONT, SPHERE, Builder, quat_mul
from palmcast.world.objects.common import RGBA, ObjectError

__all__ = ["HANDLE_SHAPES", "Handle", "HandleShape", "add_handle"]

HandleShape = Literal["bar", "knob"]
HANDLE_SHAPES: tuple[str, ...] = ("bar", "knob")


@dataclass(frozen=True)
class Handle:
    """A handle: ``shape`` (``bar`` or ``knob``), bar ``length`` (m) and colour ``rgba``."""

    shape: HandleShape = "bar"
    length: float = 0.12
    rgba: RGBA = (0.75, 0.75, 0.78, 1.0)

    def __post_init__(self) -> None:
        if self.shape not in HANDLE_SHAPES:
            raise ObjectError(f"Handle.shape: {self.shape!r} is not one of {', '.join(HANDLE_SHAPES)}")
        if not self.length > 0:
            raise ObjectError(f"Handle.length={self.length} must be > 0")


def add_handle(
    b: Builder,
    body: Any,
    role: str,
    handle: Handle,
    centre: np.ndarray,
    horizontal: bool = True,
) -> None:
    """A handle on a front face (outward −y) at ``centre`` (body frame), plus its site.

    ``bar``: a capsule of ``length`` along x (or z when not ``horizontal``) on two
    standoffs 3 cm proud of the face; ``knob``: a cylinder stem and a sphere.
    """
    shape, length, rgba = handle.shape, handle.length, handle.rgba
    cx, cy, cz = (float(v) for v in centre)
    proud = 0.03
    if shape == "bar":
        along = (1.0, 0.0, 0.0) if horizontal else (0.0, 0.0, 1.0)
        half = length / 2
        q_bar = (np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0) if horizontal else (1.0, 0.0, 0.0, 0.0)
        b.geom(
            body, f"{role}_bar", CAPSULE, (0.009, half), (cx, cy - proud, cz), rgba, q_bar
        )
        for k, sgn in enumerate((-1.0, 1.0)):
            off = np.array(along) * sgn * (half - 0.012)
            b.geom(
                body,
                f"{role}_post{k}",
                CYLINDER,
                (0.006, proud / 2),
                (cx + off[0], cy - proud / 2, cz + off[2]),
                rgba,
                QUAT_FRONT,
            )
        site_q = (
            QUAT_FRONT
            if horizontal
            else quat_mul(QUAT_FRONT, (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)))
        )
        b.site(body, role, (cx, cy - proud, cz), site_q)
    else:
        b.geom(
            body,
            f"{role}_stem",
            CYLINDER,
            (0.007, proud / 2),
            (cx, cy - proud / 2, cz),
            rgba,
            QUAT_FRONT,
        )
        b.geom(body, f"{role}_knob", SPHERE, (0.016,), (cx, cy - proud, cz), rgba)
        b.site(body, role, (cx, cy - proud, cz), QUAT_FRONT)
