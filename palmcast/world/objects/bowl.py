"""``bowl``: a free bowl holding fruit (joint role ``free``; sites ``centre`` and ``grasp``)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from palmcast.world.objects.builder import BOX, CYLINDER, QUAT_FRONT, SPHERE, Builder, quat_mul
from palmcast.world.objects.common import RGBA, Finish, ObjectError, Placement, check_positive

__all__ = ["BowlParams", "bowl_mesh", "build_bowl"]


@dataclass(frozen=True)
class BowlParams:
    """A free bowl (surface of revolution, visual mesh + primitive collision ring) with fruit in it."""

    radius: float = 0.085
    height: float = 0.065
    wall: float = 0.006
    mass: float = 0.35
    finish: Finish = Finish((0.90, 0.88, 0.80, 1.0))
    n_fruit: int = 3
    fruit_radius: float = 0.028
    fruit_rgba: tuple[RGBA, ...] = (
        (0.80, 0.12, 0.10, 1.0),
        (0.95, 0.55, 0.10, 1.0),
        (0.55, 0.75, 0.20, 1.0),
    )

    def __post_init__(self) -> None:
        check_positive(self, ("radius", "height", "wall", "mass", "fruit_radius"))
        if not 0 <= self.n_fruit <= 6:
            raise ObjectError(f"BowlParams.n_fruit={self.n_fruit}; valid: 0..6")
        if not self.fruit_rgba:
            raise ObjectError("BowlParams.fruit_rgba must hold at least one colour")


def bowl_mesh(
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


def build_bowl(b: Builder, pl: Placement, p: BowlParams) -> None:
    """The bowl (body ``bowl``, a free joint): visual mesh, collision ring, fruit, sites ``centre`` and ``grasp``."""
    body = b.body(b.spec.worldbody, "bowl", (pl.x, pl.y, pl.z + 0.001), pl.quat())
    b.free_joint(body, "bowl", "free")
    verts, faces = bowl_mesh(p.radius, p.height, p.wall)
    mesh_name = b.n("bowl_mesh")
    b.spec.add_mesh(
        name=mesh_name, uservert=verts.ravel().tolist(), userface=faces.ravel().tolist()
    )
    b.geom(
        body,
        "shell",
        mujoco.mjtGeom.mjGEOM_MESH,
        (0.0,),
        rgba=p.finish.rgba,
        collide=False,
        material=p.finish.material,
        meshname=mesh_name,
    )
    r_base = 0.55 * p.radius
    b.geom(
        body,
        "base_col",
        CYLINDER,
        (r_base, p.wall / 2),
        (0.0, 0.0, p.wall / 2),
        p.finish.rgba,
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
        quat = quat_mul(
            (np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)),
            (np.cos(slope / 2), 0.0, np.sin(slope / 2), 0.0),
        )
        b.geom(
            body,
            f"wall_col{k}",
            BOX,
            (p.wall / 2, np.pi * rm / n_seg, p.height / 2 / np.cos(slope)),
            pos,
            p.finish.rgba,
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
            SPHERE,
            (p.fruit_radius,),
            (fx * scale, fy * scale, p.wall + p.fruit_radius * (1.0 + 0.4 * (k >= 3))),
            rgba,
            mass=0.05,
        )
    b.site(body, "centre", (0.0, 0.0, p.height / 2))
    b.site(body, "grasp", (0.0, -p.radius, p.height), QUAT_FRONT)
