"""The labels stage on a hand-built clips output and FrankMocap tree."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from palmcast.data.clips import INDEX_COLUMNS, write_png, write_table
from palmcast.engine import StageContext
from palmcast.geometry import angle_deg, exp_so3
from palmcast.hands import LabelError, UnsafePickleError, mirror_pose
from stages import labels as labels_stage
from tests.fixtures_epic import (
    hand_prediction,
    malicious_pickle,
    mocap_dict,
    pickle_name,
    write_mocap,
)

W, H, T = 320, 240, 7
FRAMES = [1, 4, 7, 10, 13, 16, 19]
SHIFT = np.array([2.0, -1.5])  # camera pans: the scene moves by this many px per sampled frame


def scene(t: int) -> np.ndarray:
    rng = np.random.default_rng(11)
    big = cv2.resize(rng.integers(0, 255, (60, 80, 3), dtype=np.uint8), (W + 80, H + 80), interpolation=cv2.INTER_CUBIC)
    m = np.float32([[1, 0, -40 + SHIFT[0] * t], [0, 1, -40 + SHIFT[1] * t]])
    return cv2.warpAffine(big, m, (W, H))


def truth_pose(t: int) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Frame-1 palm px, s, (tx, ty), rotvec at sample t."""
    palm1 = np.array([100.0 + 15 * t, 80.0 + 8 * t])
    return palm1, 0.9 + 0.02 * t, np.array([0.01 * t, -0.02 * t]), np.array([0.1, 0.2 + 0.05 * t, -0.1])


def build(root: Path, bad: str | None = None) -> tuple[Path, Path]:
    clips, hands = root / "clips", root / "hands"
    rows = []
    spec = [("P01_01_0", "P01_01", "video", "right"), ("P01_01_1", "P01_01", "video", "none"),
            ("P01_02_0", "P01_02", "epic", "left"), ("P01_02_1", "P01_02", "epic", "corrupt"),
            ("P02_01_0", "P02_01", None, "right")]
    for k, (cid, vid, naming, hand) in enumerate(spec):
        frames = [f"frames/{cid}/{t}.png" for t in range(T)]
        numbers = [n + 20 * k for n in FRAMES]
        for t, rel in enumerate(frames):
            write_png(clips / rel, scene(t))
        rows.append({c: "" for c in INDEX_COLUMNS} | {
            "clip_id": cid, "narration_id": cid, "video_id": vid, "split": "train", "start_frame": str(numbers[0]),
            "frame_numbers": ";".join(map(str, numbers)), "frames": ";".join(frames), "width": str(W),
            "height": str(H), "fps": "30.0"})
        if naming is None:
            continue
        for t, n in enumerate(numbers):
            palm1, s, tr, rv = truth_pose(t)
            obs = hand_prediction(tuple(palm1 + SHIFT * t), s, tuple(tr), rv, crop=100.0, left=hand == "left")
            if hand == "none" or (hand == "right" and t == 2):
                payload = mocap_dict("x.jpg", None, None)  # {} for both hands
            elif hand == "left":
                payload = mocap_dict("x.jpg", None, obs)
            else:
                payload = mocap_dict("x.jpg", obs, None)
            path = write_mocap(hands, vid, n, naming, payload)
            if hand == "corrupt" and t == 3:
                path.write_bytes(path.read_bytes()[:100])
    if bad == "malicious":
        (hands / "P01_01" / "mocap" / pickle_name(FRAMES[4], "video")).write_bytes(malicious_pickle(root / "pwned"))
    write_table(clips / "index.csv", INDEX_COLUMNS, rows)
    return clips, hands


def run(root: Path, params: dict, bad: str | None = None) -> Path:
    clips, hands = build(root, bad)
    out = root / "out" / "labels"
    ctx = StageContext("labels", params, {"clips": clips, "hands": hands}, {"labels": out}, root, show_progress=False)
    labels_stage.run(ctx)
    return out


def expected(t: int, compensated: bool) -> np.ndarray:
    palm1, s, tr, rv = truth_pose(t)
    uv = palm1 if compensated else palm1 + SHIFT * t
    return np.array([uv[0] / W, uv[1] / H, s * 100 / W, *tr, *rv])


@pytest.mark.parametrize("egomotion", [False, True])
def test_stage_outputs(tmp_path: Path, egomotion: bool) -> None:
    out = run(tmp_path, {"hand": "auto", "mirror_left": True, "egomotion": egomotion})
    traj, valid = np.load(out / "trajectories.npy"), np.load(out / "valid.npy")
    assert traj.dtype == np.float32 and traj.shape == (2, T, 8) and valid.shape == (2, T)
    assert valid[0].tolist() == [True, True, False, True, True, True, True] and valid[1].all()
    tol = 0.6 / W if egomotion else 1e-5  # homographies fitted from features: sub-pixel
    for t in range(T):
        for n in range(2):
            want = expected(t, egomotion)
            if n == 1:  # the left hand: its labels are mirrored into the right-hand frame
                want = mirror_pose(want)
            if n == 0 and t == 2:
                want[:2] = (expected(1, egomotion)[:2] + expected(3, egomotion)[:2]) / 2  # interpolated
                if not egomotion:
                    continue
            assert np.allclose(traj[n, t, :2], want[:2], atol=tol), (n, t)
            if not (n == 0 and t == 2):
                assert np.allclose(traj[n, t, 2:5], want[2:5], atol=1e-5)
                assert angle_deg(exp_so3(traj[n, t, 5:].astype(float)), exp_so3(want[5:])) < 0.01
    assert np.array_equal(traj[:, 0, :2] > 0, np.ones((2, 2), bool))  # h_1 is absolute, not zero
    clips = (out / "clips.csv").read_text().splitlines()
    assert clips[0].startswith("clip_id,") and clips[0].endswith(",hand,naming")
    assert [c.split(",")[0] for c in clips[1:]] == ["P01_01_0", "P01_02_0"]
    assert clips[0].endswith(",mirrored,hand,naming")
    assert clips[1].endswith(",0,right,video") and clips[2].endswith(",1,left,epic")
    q = json.loads((out / "quality.json").read_text())
    assert q["rejections"] == {"bad_pickle": 1, "hand_never_visible": 1, "no_hand_outputs": 1}
    assert q["naming"] == {"epic": 1, "none": 1, "video": 1} and q["clips_kept"] == 2
    rej = (out / "rejections.csv").read_text()
    assert "P01_02_1" in rej and "truncated or corrupt pickle" in rej and "frame_0000000070" in rej
    boxes = np.load(out / "hand_boxes.npy")  # (N, T, 2 hands, box + wrist + knuckle), normalised
    assert boxes.shape == (2, T, 2, 8) and boxes.dtype == np.float32
    seen = np.isfinite(boxes[..., 0])
    assert seen[0, :, 0].tolist() == valid[0].tolist() and not seen[0, :, 1].any()  # clip 0: the right hand
    assert seen[1, :, 1].all()  # clip 1: the left hand (mirrored with its labels)
    lx, _, lw, _ = boxes[1, 0, 1, :4]  # the mirrored box still holds the mirrored palm label
    assert lx <= traj[1, 0, 0] <= lx + lw and not (lx <= 1 - traj[1, 0, 0] <= lx + lw)
    assert np.allclose(boxes[0, 0, 0, 2:4], [100.0 / W, 100.0 / H])  # the 100 px crop, normalised
    x, y, w, h = boxes[0, 0, 0, :4]
    assert x <= boxes[0, 0, 0, 4] <= x + w and y <= boxes[0, 0, 0, 5] <= y + h  # the wrist lies in its box


def test_stage_is_deterministic(tmp_path: Path) -> None:
    a = run(tmp_path / "a", {"hand": "auto", "mirror_left": True, "egomotion": True})
    b = run(tmp_path / "b", {"hand": "auto", "mirror_left": True, "egomotion": True})
    for name in ("trajectories.npy", "valid.npy", "quality.json", "clips.csv"):
        assert hashlib.sha256((a / name).read_bytes()).digest() == hashlib.sha256((b / name).read_bytes()).digest()


def test_right_hand_only_and_mirror(tmp_path: Path) -> None:
    out = run(tmp_path / "r", {"hand": "right"})
    q = json.loads((out / "quality.json").read_text())
    assert q["clips_kept"] == 1 and q["rejections"]["hand_never_visible"] == 2
    out = run(tmp_path / "m", {"hand": "left", "mirror_left": True})
    traj = np.load(out / "trajectories.npy")
    assert traj.shape[0] == 1 and np.isclose(traj[0, 0, 0], 1 - expected(0, False)[0], atol=1e-5)


def test_malicious_pickle_stops_the_stage_and_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(UnsafePickleError, match="refuses to load global"):
        run(tmp_path, {}, bad="malicious")
    assert not (tmp_path / "pwned").exists() and not (tmp_path / "out" / "labels").exists()


def test_nothing_kept_and_bad_params(tmp_path: Path) -> None:
    with pytest.raises(LabelError, match=r"no clip kept a trajectory .*hand_never_visible"):
        run(tmp_path, {"hand": "right", "max_missing": 0})
    with pytest.raises(LabelError, match=r"hand='both'; valid: \['right', 'left', 'auto'\]"):
        run(tmp_path / "x", {"hand": "both"})
    for hand in ("auto", "left"):  # left hands only when image and labels are mirrored together
        with pytest.raises(LabelError, match=rf"hand='{hand}' needs mirror_left: true"):
            run(tmp_path / f"u{hand}", {"hand": hand})
    with pytest.raises(LabelError, match=r"unknown labels params \['T'\]"):
        run(tmp_path / "y", {"T": 7})


def test_missing_sampled_frame_is_taken_from_a_neighbouring_video_frame(tmp_path: Path) -> None:
    clips, hands = build(tmp_path)
    palm1, s, tr, rv = truth_pose(2)
    near = hand_prediction(tuple(palm1 + SHIFT * 2), s, tuple(tr), rv, crop=100.0)
    write_mocap(hands, "P01_01", FRAMES[2] + 1, "video", mocap_dict("x.jpg", near, None))
    out = tmp_path / "out" / "labels"
    ctx = StageContext("labels", {"hand": "auto", "mirror_left": True, "search_frames": 1}, {"clips": clips, "hands": hands},
                       {"labels": out}, tmp_path, show_progress=False)
    labels_stage.run(ctx)
    traj, valid = np.load(out / "trajectories.npy"), np.load(out / "valid.npy")
    assert not valid[0, 2]  # not detected at the sampled frame itself ...
    assert np.allclose(traj[0, 2, :5], expected(2, False)[:5], atol=1e-5)  # ... but taken from frame + 1
    assert json.loads((out / "quality.json").read_text())["frames_from_neighbours"] == 1


@pytest.mark.parametrize("failure", ["reject", "still"])
def test_failed_homography_says_why_and_the_param_decides(tmp_path: Path, failure: str) -> None:
    clips, hands = build(tmp_path)
    write_png(clips / "frames" / "P01_01_0" / "3.png", np.zeros((H, W, 3), np.uint8))  # a blank frame: no features
    out = tmp_path / "out" / "labels"
    ctx = StageContext("labels", {"hand": "auto", "mirror_left": True, "egomotion": True, "egomotion_failure": failure},
                       {"clips": clips, "hands": hands}, {"labels": out}, tmp_path, show_progress=False)
    labels_stage.run(ctx)
    q = json.loads((out / "quality.json").read_text())
    rej = (out / "rejections.csv").read_text()
    if failure == "reject":
        assert q["egomotion_failures"] == {"clips_rejected": 1, "clips_treated_still": 0, "pairs_treated_still": 0}
        assert q["clips_kept"] == 1 and q["rejections"]["egomotion_failed"] == 1
        # the cause: what each method found against min_inliers
        assert "no homography between frames 7 and 10: tracking: 0 corners < min_inliers 12; ORB: " in rej
    else:  # the camera is taken as still across the two pairs that touch the blank frame
        assert q["egomotion_failures"] == {"clips_rejected": 0, "clips_treated_still": 1, "pairs_treated_still": 2}
        assert q["clips_kept"] == 2 and "egomotion_failed" not in q["rejections"]
    with pytest.raises(LabelError, match=r"egomotion_failure='ignore'; valid: \['reject', 'still'\]"):
        run(tmp_path / "x", {"egomotion_failure": "ignore"})
