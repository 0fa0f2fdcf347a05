"""Hand removal before encoding: the hand and its forearm are inpainted, nothing else changes."""

from __future__ import annotations

import numpy as np
import pytest

from palmcast.features.errors import FeaturesError
from palmcast.features.hand_removal import removal_mask, remove_hands

NAN_HAND = [np.nan] * 8


def _scene() -> tuple[np.ndarray, np.ndarray]:
    """A grey 100x200 image with a red 'hand' box at (80..100, 40..60) and an 'arm' running down from it."""
    img = np.full((100, 200, 3), 128, np.uint8)
    img[40:60, 80:100] = (220, 40, 40)
    img[60:100, 85:95] = (200, 160, 120)
    # box [x, y, w, h], wrist at the box's bottom centre, knuckle above it: the arm points down
    hand = np.array([80 / 200, 40 / 100, 20 / 200, 20 / 100, 90 / 200, 60 / 100, 90 / 200, 45 / 100])
    return img, hand


def test_hand_and_forearm_are_inpainted_and_the_rest_is_untouched():
    img, hand = _scene()
    out = remove_hands(img, np.stack([hand, NAN_HAND]), pad=0.25)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert np.array_equal(img[40:60, 80:100, 0], np.full((20, 20), 220))  # the input is not changed
    assert np.abs(out[35:100, 75:105].astype(int) - 128).max() < 12  # hand and arm gone: background grey
    mask = removal_mask(img.shape[:2], hand[None], 0.25)
    assert mask[20:30].max() == 0  # above the hand: nothing masked (the arm runs down, not up)
    assert np.array_equal(out[mask == 0], img[mask == 0])


def test_undetected_hands_leave_the_image_as_it_is_and_bad_input_is_refused():
    img, _ = _scene()
    assert np.array_equal(remove_hands(img, np.array([NAN_HAND, NAN_HAND])), img)
    with pytest.raises(FeaturesError, match="uint8"):
        remove_hands(img.astype(np.float32), np.array([NAN_HAND]))
    with pytest.raises(FeaturesError, match="pad"):
        remove_hands(img, np.array([NAN_HAND]), pad=-1)
