"""Inverse kinematics of the Panda's TCP with mink: reach a pose, or say it cannot.

Differential IK on the bare Panda (``palmcast.world.robot.panda_kinematics_model``:
the scene's base, joints and TCP site, without the scene): each iteration solves

.. math::  \\min_{\\Delta q}\\ \\|J_{tcp}\\Delta q + k\\,e_{tcp}\\|^2_{W}
           + c_p\\,\\|\\Delta q + (q - q_{home})\\|^2 + \\lambda\\|\\Delta q\\|^2

subject to the joint limits (mink ``FrameTask`` + ``PostureTask`` +
``ConfigurationLimit``, solver daqp), and integrates ``q ← q + Δq``.

**Tolerances (the paper: 10% position, 20% orientation).** A waypoint is a
*step* from the previous target ``(p_prev, R_prev)`` (the TCP's pose when the
trajectory starts) to ``(p, R)``. It is reached when

- position error ``‖p_tcp − p‖ ≤ max(0.10 · ‖p − p_prev‖, 5 mm)`` and
- orientation error ``∠(R_tcpᵀ R) ≤ max(0.20 · ∠(R_prevᵀ R), 0.05 rad)``,

i.e. the percentages are of the commanded motion, with floors so that a
zero-length step still has a tolerance. IK iterates until the error is below
a tight stop (1 mm, 0.01 rad), stalls, or ``max_iters`` pass; it never loops
longer, and it reports ``reached=False`` (unreachable) instead of raising.
"""

from __future__ import annotations

from ctypes import c_int
from dataclasses import dataclass

import daqp
import mink
import numpy as np
from mink.exceptions import NoSolutionFound
from mink.solve_ik import _compute_qp_inequalities, _compute_qp_objective

from palmcast.deploy.errors import IKError
from palmcast.world.robot import HOME_Q, panda_kinematics_model

__all__ = ["IKParams", "IKResult", "PandaIK", "rotation_angle"]


@dataclass(frozen=True)
class IKParams:
    """IK knobs: the paper's 10% / 20% tolerances, mink integration step, posture cost 1e-3 and damping 1e-3 (docs/robot.md, "IK")."""

    position_fraction: float = 0.10
    orientation_fraction: float = 0.20
    position_floor: float = 0.005  # m
    orientation_floor: float = 0.05  # rad
    stop_position: float = 1e-3
    stop_orientation: float = 1e-2
    max_iters: int = 80
    dt: float = 0.05
    damping: float = 1e-3
    posture_cost: float = 1e-3
    orientation_cost: float = 1.0

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (trials.execute.ik.)
        for name in (
            "position_fraction",
            "orientation_fraction",
            "position_floor",
            "orientation_floor",
            "dt",
        ):
            if not getattr(self, name) > 0:
                raise IKError(f"{name}: {getattr(self, name)} must be > 0")
        if self.max_iters < 1:
            raise IKError(f"max_iters: {self.max_iters} must be >= 1")


@dataclass(frozen=True)
class IKResult:
    """The joint solution (7,), whether it meets the tolerance, its errors and tolerances, iterations."""

    q: np.ndarray
    reached: bool
    position_error: float
    orientation_error: float
    position_tolerance: float
    orientation_tolerance: float
    iterations: int


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Geodesic angle ``∠(R_aᵀ R_b) = arccos((tr(R_aᵀ R_b) − 1)/2)`` in radians."""
    c = (np.trace(np.asarray(r_a).T @ np.asarray(r_b)) - 1.0) / 2.0
    # min/max rather than np.clip: the same number (NaN stays NaN), without a ufunc call on a
    # scalar (IK evaluates this about 500 times per trial)
    return float(np.arccos(min(max(c, -1.0), 1.0)))


class PandaIK:
    """Reusable IK solver for the Panda TCP (site ``panda/tcp``).

    ``reference=True`` steps with ``mink.solve_ik`` itself; the default steps with
    :meth:`_velocity`, the same computation without its wrappers (the same numbers, bit for
    bit: `tests/deploy/test_ik.py`; a learned forecast's unreachable waypoints take up to
    ``max_iters`` steps each, about 500 per trial, so the wrappers cost a third of a trial).
    """

    def __init__(self, params: IKParams | None = None, reference: bool = False) -> None:
        self.params = params or IKParams()
        self.reference = reference
        self.model = panda_kinematics_model()
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(
            "panda/tcp",
            "site",
            position_cost=1.0,
            orientation_cost=self.params.orientation_cost,
            lm_damping=1e-3,
        )
        self.posture_task = mink.PostureTask(self.model, cost=self.params.posture_cost)
        q_home = np.zeros(self.model.nq)
        q_home[:7] = HOME_Q
        q_home[7:] = 0.04
        self.posture_task.set_target(q_home)
        self.limits = [mink.ConfigurationLimit(self.model)]

    def _velocity(self) -> np.ndarray:
        """One IK step's joint velocity: ``mink.solve_ik(configuration, tasks, dt, "daqp", damping, limits)``.

        mink 1.3's own steps, calling the same functions in the same order, minus what never
        changes a number here: its limit check only logs, and qpsolvers' ``Problem`` /
        ``solve_problem`` / ``daqp_solve_problem`` only validate and repackage the arrays
        before ``daqp.solve`` — here with the arguments qpsolvers 4.13 passes for a problem
        with inequalities only (``bupper = h``, ``blower = -1e30``, ``sense = 0``).
        """
        p, conf = self.params, self.configuration
        H, c = _compute_qp_objective(conf, [self.frame_task, self.posture_task], p.damping)
        G, h = _compute_qp_inequalities(conf, self.limits, p.dt)
        if G is None or H.ndim != 2 or c.ndim != 1 or h.ndim != 1:  # not the shape above: mink decides
            return mink.solve_ik(conf, [self.frame_task, self.posture_task], p.dt, "daqp",
                                 damping=p.damping, limits=self.limits)
        x, _, exitflag, _ = daqp.solve(H, c, G, h, np.full(h.shape[0], -1e30), np.zeros(h.shape[0], dtype=c_int),
                                       primal_start=None)
        if exitflag <= 0:
            raise NoSolutionFound("daqp")
        return x / p.dt

    def tcp_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: TCP position (3,) and rotation (3, 3) at arm joints ``q`` (7,)."""
        self._set(q)
        t = self.configuration.get_transform_frame_to_world("panda/tcp", "site")
        return t.translation(), t.rotation().as_matrix()

    def _set(self, q: np.ndarray) -> None:
        full = np.zeros(self.model.nq)
        full[:7] = q
        full[7:] = 0.04
        self.configuration.update(full)

    def solve(
        self,
        q_start: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        prev_position: np.ndarray,
        prev_rotation: np.ndarray,
        max_iters: int | None = None,
    ) -> IKResult:
        """Joint values (7,) that bring the TCP to ``(position, rotation)`` from ``q_start``.

        ``prev_*`` is the previous target (or the start pose): it sets the step's
        tolerance (module docstring). ``max_iters`` overrides the parameter (e.g. for
        intermediate sub-targets, which need not converge).
        """
        p = self.params
        position = np.asarray(position, float)
        rotation = np.asarray(rotation, float)
        if position.shape != (3,) or rotation.shape != (3, 3):
            raise IKError(
                f"ik.py: target must be (3,) and (3, 3), got {position.shape}, {rotation.shape}"
            )
        pos_tol = max(
            p.position_fraction * float(np.linalg.norm(position - prev_position)), p.position_floor
        )
        rot_tol = max(
            p.orientation_fraction * rotation_angle(prev_rotation, rotation), p.orientation_floor
        )
        self._set(np.clip(q_start, self.model.jnt_range[:7, 0], self.model.jnt_range[:7, 1]))
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rotation), position)
        self.frame_task.set_target(target)
        best_q, best_cost = self.configuration.q[:7].copy(), np.inf
        best = (np.inf, np.inf)
        iterations = 0
        for _ in range(p.max_iters if max_iters is None else max(1, max_iters)):
            iterations += 1
            if self.reference:
                vel = mink.solve_ik(
                    self.configuration,
                    [self.frame_task, self.posture_task],
                    p.dt,
                    "daqp",
                    damping=p.damping,
                    limits=self.limits,
                )
            else:
                vel = self._velocity()
            self.configuration.integrate_inplace(vel, p.dt)
            tcp = self.configuration.get_transform_frame_to_world("panda/tcp", "site")
            e_pos = float(np.linalg.norm(tcp.translation() - position))
            e_rot = rotation_angle(tcp.rotation().as_matrix(), rotation)
            cost = e_pos / pos_tol + e_rot / rot_tol
            if cost < best_cost:
                best_cost, best_q, best = cost, self.configuration.q[:7].copy(), (e_pos, e_rot)
            if e_pos < p.stop_position and e_rot < p.stop_orientation:
                break
            if np.linalg.norm(vel) * p.dt < 1e-6:  # stalled (limits or singularity)
                break
        e_pos, e_rot = best
        return IKResult(
            best_q,
            e_pos <= pos_tol and e_rot <= rot_tol,
            e_pos,
            e_rot,
            pos_tol,
            rot_tol,
            iterations,
        )
