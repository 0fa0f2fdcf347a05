"""The palm → TCP map: a proper rotation, an exact inverse, the documented axes."""

import numpy as np
from scipy.spatial.transform import Rotation

from palmcast.deploy.gripper import PALM_TO_TCP, R_HAND_TCP, palm_from_tcp, tcp_from_palm


def test_hand_to_tcp_is_a_rotation_with_documented_axes() -> None:
    np.testing.assert_allclose(R_HAND_TCP.T @ R_HAND_TCP, np.eye(3))
    assert np.linalg.det(R_HAND_TCP) == 1.0
    np.testing.assert_array_equal(R_HAND_TCP[:, 2], [0, -1, 0])  # approach = palm normal (−y)
    np.testing.assert_array_equal(R_HAND_TCP[:, 1], [1, 0, 0])  # closing axis = finger direction


def test_palm_tcp_round_trip() -> None:
    rng = np.random.default_rng(0)
    for r in Rotation.random(20, random_state=1).as_matrix():
        p = rng.normal(size=3)
        pt, rt = tcp_from_palm(p, r)
        assert (
            np.linalg.norm(pt - p) == PALM_TO_TCP
            or abs(np.linalg.norm(pt - p) - PALM_TO_TCP) < 1e-12
        )
        np.testing.assert_allclose(rt[:, 2], -r[:, 1])
        pb, rb = palm_from_tcp(pt, rt)
        np.testing.assert_allclose(pb, p, atol=1e-12)
        np.testing.assert_allclose(rb, r, atol=1e-12)
