"""Inverse kinematics of the Panda's TCP with mink: reach a pose, or say it cannot.

Differential IK on the bare Panda (``palmcast.world.panda.panda_kinematics_model``:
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

import importlib.metadata
from ctypes import c_int
from dataclasses import dataclass

import daqp
import mink
import mujoco
import numpy as np
from mink.exceptions import NoSolutionFound

from palmcast.deploy.errors import IKError
from palmcast.world.panda import panda_kinematics_model
from palmcast.world.robot import HOME_Q

__all__ = ["IKParams", "IKResult", "PandaIK", "rotation_angle"]

# qpsolvers' DAQP ``sense`` dtype (ctypes c_int), resolved once: numpy's ctypes lookup costs
# more than the array
_C_INT = np.dtype(c_int)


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
    :meth:`_velocity`, the same arithmetic without its wrappers and per-step constants (the
    same numbers, bit for bit: `tests/deploy/test_ik.py`). A learned forecast's unreachable
    waypoints take up to ``max_iters`` steps each, about 500 per trial, and mink's
    generality cost most of each step.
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
        self.lean = not reference and self._prepare_lean()

    def _velocity(self) -> np.ndarray:
        """One IK step's joint velocity, as ``mink.solve_ik(configuration, tasks, dt, "daqp", damping, limits)``.

        mink 1.3.0's own arithmetic, operation by operation and in its order, minus what never
        changes a number: its limit check only logs; the posture task's Jacobian (the identity,
        times its cost), the limits' constraint matrix ``[P; −P]`` and the task costs are the
        same at every step, so they are made once; qpsolvers' ``Problem`` / ``solve_problem``
        / ``daqp_solve_problem`` only validate and repackage the arrays before ``daqp.solve``,
        here called with the arguments qpsolvers 4.13 passes for inequalities only
        (``bupper = h``, ``blower = −1e30``, ``sense = 0``). The frame task's error and
        Jacobian are mink's own call. Another mink version steps with ``mink.solve_ik``.
        """
        p, conf, ft, pt, lim = self.params, self.configuration, self.frame_task, self.posture_task, self.limits[0]
        m, nv = self.model, self.model.nv
        q = conf.data.qpos.copy()  # Configuration.q
        # FrameTask.compute_qp_residual -> Task._weighted_residual
        err_f, jac_f = ft._error_and_jacobian(conf)  # noqa: SLF001
        we_f = ft.cost * (-ft.gain * err_f)
        wj_f = ft.cost[:, None] * jac_f
        mu_f = ft.lm_damping * float(we_f @ we_f)
        # PostureTask.compute_error (q ⊖ q_home) -> Task._weighted_residual (Jacobian: constant)
        err_p = np.empty(nv)
        mujoco.mj_differentiatePos(m, err_p, 1.0, pt.target_q, q)
        if pt._v_ids is not None:  # noqa: SLF001
            err_p[pt._v_ids] = 0.0  # noqa: SLF001
        we_p = pt.cost * (-pt.gain * err_p)
        mu_p = pt.lm_damping * float(we_p @ we_p)
        # solve_ik._compute_qp_objective
        W = np.vstack([wj_f, self._posture_wj])
        H = W.T @ W
        c = -(np.concatenate([we_f, we_p]) @ W)
        mu_total = 0.0
        mu_total += mu_f
        mu_total += mu_p
        H.flat[:: nv + 1] += p.damping + mu_total
        # ConfigurationLimit.compute_qp_inequalities (no ball joints)
        dq_max = np.empty(nv)
        mujoco.mj_differentiatePos(m, dq_max, 1.0, q, lim.upper)
        dq_min = np.empty(nv)
        mujoco.mj_differentiatePos(m, dq_min, 1.0, lim.lower, q)
        p_min = lim.gain * dq_min[lim.indices]
        p_max = lim.gain * dq_max[lim.indices]
        h = np.hstack([p_max, p_min])
        # daqp takes writable buffers: a fresh copy of G each step, as mink's vstack makes one
        x, _, exitflag, _ = daqp.solve(H, c, self._limit_G.copy(), h, np.full(h.shape[0], -1e30),
                                       np.zeros(h.shape[0], dtype=_C_INT), primal_start=None)
        if exitflag <= 0:
            raise NoSolutionFound("daqp")
        return x / p.dt

    def _prepare_lean(self) -> bool:
        """The constants of :meth:`_velocity`; False where its replica of mink does not apply."""
        lim = self.limits[0]
        if (importlib.metadata.version("mink") != "1.3.0" or lim.projection_matrix is None
                or len(lim._ball_qposadr) or self.posture_task.target_q is None):  # noqa: SLF001
            return False
        pt = self.posture_task
        self._posture_wj = pt.cost[:, None] * pt.compute_jacobian(self.configuration)
        self._posture_wj.setflags(write=False)
        self._limit_G = np.vstack([lim.projection_matrix, -lim.projection_matrix])
        self._limit_G.setflags(write=False)
        return True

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
            if self.lean:
                vel = self._velocity()
                self.configuration.integrate_inplace(vel, p.dt)
                # the TCP pose as mink's SE3 holds it, without the SE3/SO3 objects: translation
                # wxyz_xyz[4:], rotation mju_quat2Mat(wxyz); a vector's np.linalg.norm is
                # np.sqrt(x.dot(x)) (numpy's own definition for ord=None)
                tcp = self.configuration._get_transform_frame_to_world_wxyz_xyz("panda/tcp", "site")  # noqa: SLF001
                d = tcp[4:] - position
                e_pos = float(np.sqrt(d.dot(d)))
                mat = np.empty(9)
                mujoco.mju_quat2Mat(mat, tcp[:4])
                e_rot = rotation_angle(mat.reshape(3, 3), rotation)
                step = np.sqrt(vel.dot(vel)) * p.dt
            else:
                vel = mink.solve_ik(
                    self.configuration,
                    [self.frame_task, self.posture_task],
                    p.dt,
                    "daqp",
                    damping=p.damping,
                    limits=self.limits,
                )
                self.configuration.integrate_inplace(vel, p.dt)
                tcp = self.configuration.get_transform_frame_to_world("panda/tcp", "site")
                e_pos = float(np.linalg.norm(tcp.translation() - position))
                e_rot = rotation_angle(tcp.rotation().as_matrix(), rotation)
                step = np.linalg.norm(vel) * p.dt
            cost = e_pos / pos_tol + e_rot / rot_tol
            if cost < best_cost:
                best_cost, best_q, best = cost, self.configuration.q[:7].copy(), (e_pos, e_rot)
            if e_pos < p.stop_position and e_rot < p.stop_orientation:
                break
            if step < 1e-6:  # stalled (limits or singularity)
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
