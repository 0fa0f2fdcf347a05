"""Left-hand clips: the features stage mirrors a clip's frames exactly when labels mirrored its track."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

from palmcast.features import BackboneConfig, encode_images, load_backbone
from palmcast.features.clip_tokens import clip_image, encode_clips, mirrored_rows
from palmcast.features.hand_removal import remove_hands
from palmcast.hands import mirror_pose
from palmcast.hands.labels import mirror_boxes

W, H = 96, 64


def _frame(path: Path, x: int) -> np.ndarray:
    """A grey frame with a red 'palm' blob centred at pixel column ``x``, row 30."""
    img = np.full((H, W, 3), 120, np.uint8)
    img[26:35, x - 4 : x + 5] = (230, 30, 30)
    cv2.imwrite(str(path), img[..., ::-1])
    return img


def _red_column(img: np.ndarray) -> float:
    return float(np.nonzero((img[..., 0] > 200) & (img[..., 1] < 80))[1].mean())


def test_a_mirrored_clip_has_its_frames_mirrored_and_an_unmirrored_one_does_not(tmp_path: Path) -> None:
    x = 20
    _frame(tmp_path / "f.png", x)
    label = np.array([x / (W - 1), 30 / (H - 1), 0.1, 0.0, 0.0, 0.3, 0.2, -0.1])  # palm at the blob
    for mirrored in (False, True):
        img = clip_image(tmp_path / "f.png", mirrored)
        h = mirror_pose(label) if mirrored else label
        # the labelled palm x lands on the blob in the image the encoder sees
        assert abs(_red_column(img) / (W - 1) - h[0]) < 1e-6, mirrored
    assert abs(_red_column(clip_image(tmp_path / "f.png", True)) - (W - 1 - x)) < 1e-6


def test_mirrored_boxes_cover_the_hand_in_the_mirrored_frame(tmp_path: Path) -> None:
    img = _frame(tmp_path / "f.png", 20)
    box = np.array([[14 / W, 24 / H, 13 / W, 13 / H, 20 / W, 36 / H, 20 / W, 28 / H], [np.nan] * 8])
    flipped = clip_image(tmp_path / "f.png", True)
    cleaned = remove_hands(flipped, mirror_boxes(box), 0.25)
    assert not ((cleaned[..., 0] > 200) & (cleaned[..., 1] < 80)).any()  # the blob is gone
    assert (remove_hands(flipped, box, 0.25)[..., 0] > 200).any()  # unmirrored boxes miss it
    assert np.allclose(mirror_boxes(mirror_boxes(box)), box, equal_nan=True)
    assert img.shape == flipped.shape


def test_encode_clips_encodes_mirrored_rows_from_flipped_frames(tmp_path: Path) -> None:
    paths = []
    for i, x in enumerate((20, 70)):
        _frame(tmp_path / f"{i}.png", x)
        paths.append([tmp_path / f"{i}.png"] * 2)
    with (tmp_path / "clips.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, ["clip_id", "mirrored"])
        w.writeheader()
        w.writerows([{"clip_id": "a", "mirrored": "0"}, {"clip_id": "b", "mirrored": "1"}])
    flags = mirrored_rows(tmp_path)
    assert flags.tolist() == [False, True]
    bb = load_backbone(BackboneConfig(weights="packaged", input_size=(64, 96)))
    first, _, _ = encode_clips(bb, paths, [0, 1], None, 0.25, False, lambda it, *a: it, flags)
    want = encode_images(bb, [clip_image(paths[0][0], False), clip_image(paths[1][0], True)])
    assert np.array_equal(first, want)
    unflipped = encode_images(bb, [clip_image(paths[1][0], False)])
    assert not np.array_equal(first[1], unflipped[0])
