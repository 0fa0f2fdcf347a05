"""The tight hand mask: the hand goes, what it is about to touch stays in view."""

from __future__ import annotations

import numpy as np

from palmcast.features.hand_removal import removal_mask


def _hand() -> tuple[np.ndarray, np.ndarray]:
    """A hand of 21 joints spanning x 90..110, y 40..60 of a 200 x 100 image, pointing up; its crop box 40 px."""
    px = np.zeros((21, 2))
    px[0] = (100, 60)  # wrist
    for f in range(5):
        x = 90 + 5 * f
        for k in range(4):
            px[1 + 4 * f + k] = (x, 55 - 5 * k)
    joints = px / [200, 100]
    box = np.array([80 / 200, 30 / 100, 40 / 200, 40 / 100, 100 / 200, 60 / 100, 100 / 200, 45 / 100])
    return box, joints


def test_joint_mask_is_tighter_than_the_padded_box_and_keeps_a_handle_beside_the_hand() -> None:
    box, joints = _hand()
    loose = removal_mask((100, 200), box[None], 0.25)
    tight = removal_mask((100, 200), box[None], 0.25, joints[None])
    assert tight[45, 100] and tight[58, 100]  # the palm is masked
    assert tight[80:, 100].all()  # and the forearm below the wrist
    handle = (slice(38, 42), slice(113, 118))  # just right of the fingers, inside the padded box
    assert loose[handle].all() and not tight[handle].any()
    assert tight.sum() < 0.6 * loose.sum()


def test_hands_without_joints_fall_back_to_the_box() -> None:
    box, _ = _hand()
    nan = np.full((1, 21, 2), np.nan)
    assert np.array_equal(removal_mask((100, 200), box[None], 0.25, nan), removal_mask((100, 200), box[None], 0.25))
