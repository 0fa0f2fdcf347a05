"""The labels preview draws each clip's labelled palm track where its coordinates say, byte-stably."""

from __future__ import annotations

import cv2
import numpy as np

from palmcast.hands.preview import write_sheets


def _clip(root, clip_id, t=3):
    rels = []
    for k in range(t):
        rel = f"frames/{clip_id}/{k}.png"
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / rel), np.full((120, 160, 3), 90, np.uint8))
        rels.append(rel)
    return {"clip_id": clip_id, "split": "train", "verb": "open", "noun": "drawer", "frames": ";".join(rels)}


def test_sheet_draws_the_track_from_green_to_red_and_is_byte_stable(tmp_path):
    rows = [_clip(tmp_path, "P01_01_0"), _clip(tmp_path, "P01_01_1")]
    traj = np.zeros((2, 3, 8), np.float32)
    traj[:, :, 0] = [0.25, 0.5, 0.75]  # left to right along row y = 0.5
    traj[:, :, 1] = 0.5
    valid = np.ones((2, 3), bool)
    boxes = np.full((2, 3, 2, 8), np.nan, np.float32)
    a = write_sheets(rows, tmp_path, traj, valid, boxes, tmp_path / "a", clips=2, per_sheet=2)
    b = write_sheets(rows, tmp_path, traj, valid, boxes, tmp_path / "b", clips=2, per_sheet=2)
    assert [p.name for p in a] == ["labels_0.png"] and a[0].read_bytes() == b[0].read_bytes()
    img = cv2.imread(str(a[0]))
    band = next(y for y in range(img.shape[0]) if tuple(img[y, 1]) == (90, 90, 90))  # first picture row (no text at x=1)
    first = img[band + 60, 40].astype(int)  # h_1 of the first clip, on its first frame (BGR)
    last = img[band + 60, 120].astype(int)  # h_T
    assert first[1] > 150 and first[2] < 100  # green
    assert last[2] > 150 and last[1] < 100  # red
    assert img.shape[0] > 2 * 120 and img.shape[1] >= 3 * 160  # two clips, three frames each
