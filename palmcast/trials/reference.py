"""The reference code path of a trial: how the trials ran before they were made cheaper.

Every speed-up of the trials claims the same numbers, bit for bit. This module keeps the
former way of each, so that a test (`tests/trials/test_reference_identity.py`) and the
benchmark (`benchmarks/trials.py --compare`) can run trials both ways in one process:

- RGB-D renders: MuJoCo's two passes (`palmcast.world.rendering.render_rgbd_two_pass`)
  instead of one;
- IK steps: ``mink.solve_ik`` itself (`PandaIK(reference=True)`) instead of its computation
  without wrappers;
- IK sub-target rotations: one ``Slerp`` call per sub-target instead of one per segment;
- the rotation angle clipped with ``np.clip``.

:func:`reference_path` switches all of them for the duration of a ``with`` block.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from palmcast.deploy import execute, ik
from palmcast.trials import runner
from palmcast.world import rendering
from palmcast.world.robot import RobotScene

__all__ = ["reference_path"]


def _rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    c = (np.trace(np.asarray(r_a).T @ np.asarray(r_b)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _plan_segment(ik_: ik.PandaIK, q: np.ndarray, p0: np.ndarray, r0: np.ndarray, p1: np.ndarray,
                  r1: np.ndarray, params: execute.ExecuteParams) -> tuple[list[np.ndarray], ik.IKResult]:
    dist, turn = float(np.linalg.norm(p1 - p0)), ik.rotation_angle(r0, r1)
    n = int(np.ceil(max(dist / params.max_step, turn / params.max_turn, 1.0)))
    n = min(n, params.max_substeps)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([r0, r1])))
    qs: list[np.ndarray] = []
    res: ik.IKResult | None = None
    for k in range(1, n + 1):
        a = k / n
        iters = None if k == n else params.substep_iters
        res = ik_.solve(q, (1 - a) * p0 + a * p1, slerp([a]).as_matrix()[0], p0, r0, iters)
        q = res.q
        qs.append(q)
    assert res is not None
    return qs, res


def _render_rgbd(scene: RobotScene) -> tuple[np.ndarray, np.ndarray]:
    scene._check_live()  # noqa: SLF001
    return rendering.render_rgbd_two_pass(scene.renderer(), scene.data, "robot_camera")


@contextlib.contextmanager
def reference_path() -> Iterator[None]:
    """Run trials the former way inside the block (module attributes swapped, then restored)."""
    swaps = [
        (RobotScene, "render_rgbd", _render_rgbd),
        (runner, "PandaIK", functools.partial(ik.PandaIK, reference=True)),
        (execute, "_plan_segment", _plan_segment),
        (ik, "rotation_angle", _rotation_angle),
        (execute, "rotation_angle", _rotation_angle),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in swaps]
    try:
        for obj, name, value in swaps:
            setattr(obj, name, value)
        yield
    finally:
        for obj, name, value in saved:
            setattr(obj, name, value)
