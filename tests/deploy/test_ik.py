"""IK reaches reachable TCP targets within the paper's tolerances and reports unreachable ones."""


import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from palmcast.deploy.errors import IKError
from palmcast.deploy.ik import IKParams, PandaIK, rotation_angle
from palmcast.world.robot import HOME_Q


@pytest.fixture(scope="module")
def ik() -> PandaIK:
    return PandaIK()


def test_reachable_targets_within_tolerance(ik: PandaIK) -> None:
    rng = np.random.default_rng(0)
    home = np.array(HOME_Q)
    p0, r0 = ik.tcp_pose(home)
    for _ in range(20):
        p = p0 + rng.uniform(-0.15, 0.15, 3)
        r = Rotation.from_rotvec(rng.normal(0.0, 0.3, 3)).as_matrix() @ r0
        res = ik.solve(home, p, r, p0, r0)
        assert res.reached
        # the solution really puts the TCP there (forward kinematics)
        pf, rf = ik.tcp_pose(res.q)
        assert np.linalg.norm(pf - p) <= res.position_tolerance
        assert rotation_angle(rf, r) <= res.orientation_tolerance
        assert res.position_tolerance == max(0.1 * np.linalg.norm(p - p0), 0.005)


@pytest.mark.timeout(60)  # a hang guard; the bound that matters is the iteration cap below (speed: benchmarks)
def test_unreachable_is_reported_within_the_iteration_cap(ik: PandaIK) -> None:
    home = np.array(HOME_Q)
    p0, r0 = ik.tcp_pose(home)
    res = ik.solve(home, np.array([1.6, 0.0, 0.3]), r0, p0, r0)
    assert not res.reached
    assert res.iterations <= ik.params.max_iters
    assert res.position_error > res.position_tolerance


def test_joint_limits_respected(ik: PandaIK) -> None:
    home = np.array(HOME_Q)
    p0, r0 = ik.tcp_pose(home)
    res = ik.solve(home, np.array([0.2, 0.5, 0.05]), r0, p0, r0)
    lo, hi = ik.model.jnt_range[:7, 0], ik.model.jnt_range[:7, 1]
    assert np.all(res.q >= lo - 1e-6) and np.all(res.q <= hi + 1e-6)


def test_bad_params_and_targets() -> None:
    with pytest.raises(IKError, match="^position_fraction: 0.0 must be > 0$"):
        IKParams(position_fraction=0.0)
    ik = PandaIK()
    with pytest.raises(IKError, match="target must be"):
        ik.solve(np.array(HOME_Q), np.zeros(2), np.eye(3), np.zeros(3), np.eye(3))


def test_lean_step_gives_mink_solve_ik_numbers_bit_for_bit() -> None:
    """The default IK step (mink's computation without its wrappers) equals ``mink.solve_ik``'s.

    Reachable, unreachable (80 iterations of creeping) and limit-bound targets, chained as a
    trajectory is (each solve starts from the previous solution), and sub-target iteration caps.
    """
    lean, ref = PandaIK(), PandaIK(reference=True)
    assert not lean.reference and ref.reference
    rng = np.random.default_rng(1)
    home = np.array(HOME_Q)
    p_prev, r_prev = lean.tcp_pose(home)
    q_lean = q_ref = home
    for k in range(40):
        far = k % 4 == 3  # a quarter out of reach (a learned forecast's typical waypoint)
        p = np.array([0.5, 0.0, 0.25]) + rng.uniform(-0.3, 0.3, 3) + (np.array([0.9, 0.0, 0.0]) if far else 0.0)
        r = Rotation.from_rotvec(rng.normal(0.0, 1.0, 3)).as_matrix() @ r_prev
        iters = None if k % 3 else 15
        a = lean.solve(q_lean, p, r, p_prev, r_prev, iters)
        b = ref.solve(q_ref, p, r, p_prev, r_prev, iters)
        assert a.q.tobytes() == b.q.tobytes()
        assert (a.reached, a.position_error, a.orientation_error, a.iterations) == (
            b.reached, b.position_error, b.orientation_error, b.iterations)
        q_lean, q_ref, p_prev, r_prev = a.q, b.q, p, r
