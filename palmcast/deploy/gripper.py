"""From a human palm pose to the Panda's tool centre point (TCP): the one place for that offset.

The paper's robot holds a Robotiq 2F gripper; our simulated Panda hand stands in
for it (a parallel gripper with the same role).

**Hand frame.** FrankMocap's global hand rotation ``(α, β, γ)`` rotates the
canonical MANO right hand into the camera. In the canonical hand frame:

- ``+x`` points from the wrist along the fingers (towards the middle finger),
- ``−y`` is the palm normal (the palm faces ``−y``),
- ``+z`` points towards the thumb side.

**TCP frame** (site ``tcp`` in ``palmcast.world.robot``, midway between the
finger pads): ``+z`` is the approach direction (out of the fingers), ``+y`` the
axis along which the fingers close, ``+x = y × z``.

**Hand → gripper rotation.** A power grasp wraps the fingers around a handle
that lies across the palm, so the gripper approaches along the palm normal and
closes along the finger direction:

.. math::  z_{tcp} = -y_{hand},\\quad y_{tcp} = x_{hand},\\quad x_{tcp} = y_{tcp} × z_{tcp} = -z_{hand}

i.e. ``R_world_tcp = R_world_hand · R_HAND_TCP`` with the columns of
``R_HAND_TCP`` the TCP axes in hand coordinates.

**Palm → TCP offset.** The palm centre touches a grasped handle; the handle's
axis, where the TCP must go, lies about one bar radius further along the palm
normal: ``PALM_TO_TCP`` = 1 cm. (With the ``depth`` rule the palm's 3D point is
the surface seen at its pixel, i.e. the handle's near side, so this small
offset lands the TCP on the handle's axis.)
``p_tcp = p_palm + R_world_hand · (0, −PALM_TO_TCP, 0)``. The oracle inverts
exactly this map (:func:`palm_from_tcp`), so both paths share one convention.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLIP", "PALM_TO_TCP", "R_HAND_TCP", "nearest_grasp", "palm_from_tcp", "tcp_from_palm"]

PALM_TO_TCP: float = 0.01  # metres, along the palm normal

# Columns: TCP x, y, z expressed in the canonical hand frame.
R_HAND_TCP: np.ndarray = np.array(
    [
        [0.0, 1.0, 0.0],
        [0.0, 0.0, -1.0],
        [-1.0, 0.0, 0.0],
    ]
)
R_HAND_TCP.setflags(write=False)

_OFFSET_HAND = np.array([0.0, -PALM_TO_TCP, 0.0])


def tcp_from_palm(p_palm: np.ndarray, r_hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP position (3,) and rotation (3, 3) from a palm position (3,) and hand rotation (3, 3), same frame."""
    r_hand = np.asarray(r_hand, float)
    p = np.asarray(p_palm, float) + r_hand @ _OFFSET_HAND
    return p, r_hand @ R_HAND_TCP


def palm_from_tcp(p_tcp: np.ndarray, r_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`tcp_from_palm`: palm position (3,) and hand rotation (3, 3)."""
    r_hand = np.asarray(r_tcp, float) @ R_HAND_TCP.T
    p = np.asarray(p_tcp, float) - r_hand @ _OFFSET_HAND
    return p, r_hand


# A parallel gripper is symmetric under a half turn about its approach axis.
FLIP: np.ndarray = np.diag([-1.0, -1.0, 1.0])
FLIP.setflags(write=False)


def nearest_grasp(r_tcp: np.ndarray, r_ref: np.ndarray) -> np.ndarray:
    """``R`` or its twin ``R · FLIP`` (same grasp), whichever is nearer to ``r_ref``.

    Nearer: larger ``tr(R_refᵀ R)``, i.e. smaller rotation angle between the two.
    """
    r_tcp = np.asarray(r_tcp, float)
    twin = r_tcp @ FLIP
    return twin if np.trace(r_ref.T @ twin) > np.trace(r_ref.T @ r_tcp) else r_tcp
