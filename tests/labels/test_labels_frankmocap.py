"""FrankMocap pickles: restricted loading, schema checks, both namings, palm pose h_t."""

from __future__ import annotations

import os
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

from palmcast.geometry import angle_deg, exp_so3
from palmcast.hands import (
    FrankMocapError,
    UnsafePickleError,
    detect_naming,
    load_prediction,
    mirror_pose,
    palm_pose,
    pickle_path,
    safe_load,
)
from tests.fixtures_epic import hand_prediction, malicious_pickle, mocap_dict, write_mocap

W, H = 456, 256


def test_malicious_pickle_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    bad = tmp_path / "00000_prediction_result.pkl"
    bad.write_bytes(malicious_pickle(marker))
    with pytest.raises(UnsafePickleError, match=r"00000_prediction_result\.pkl: refuses to load global (posix|os)\.system"):
        load_prediction(bad)
    assert not marker.exists()
    pickle.loads(bad.read_bytes())  # the control: a plain unpickler does run it
    assert marker.exists()


@pytest.mark.parametrize("payload", [eval, os.getcwd, Path])  # builtins, functions, classes
def test_other_globals_refused(tmp_path: Path, payload: object) -> None:
    p = tmp_path / "x.pkl"
    p.write_bytes(pickle.dumps({"pred_output_list": [payload]}))
    with pytest.raises(UnsafePickleError):
        safe_load(p)


@pytest.mark.parametrize("protocol", [0, 1, 2, 3, 4, 5])
def test_real_format_loads_under_every_protocol(tmp_path: Path, protocol: int) -> None:
    """As upstream writes it: OrderedDict top level (the one non-numpy global), int crop corner,
    numpy float64 ratio, ``{}`` and ``None`` for the undetected hand."""
    hand = hand_prediction((200.0, 120.0), 1.1, (0.05, -0.02), np.array([0.2, -0.4, 0.1]))
    hand["bbox_top_left"] = np.round(hand["bbox_top_left"]).astype(np.int32)
    payload = mocap_dict("f.jpg", hand, None)
    assert type(payload) is OrderedDict and payload["hand_bbox_list"][0]["left_hand"] is None
    p = tmp_path / "frame_0000000001_prediction_result.pkl"
    p.write_bytes(pickle.dumps(payload, protocol=protocol))
    assert b"OrderedDict" in p.read_bytes()
    assert type(safe_load(p)) is OrderedDict
    frame = load_prediction(p)
    assert frame.left is None  # {} means not detected
    assert np.allclose(frame.right.camera, [1.1, 0.05, -0.02], atol=1e-6)
    assert np.array_equal(frame.right.bbox_top_left, hand["bbox_top_left"])


def test_frame_without_hand_boxes_is_no_detection(tmp_path: Path) -> None:
    """Upstream writes ``pred_output_list = [None]`` when the detector gave no hand boxes at all."""
    payload = mocap_dict("f.jpg", None, None)
    payload["hand_bbox_list"], payload["pred_output_list"] = [None], [None]
    p = tmp_path / "00003_prediction_result.pkl"
    p.write_bytes(pickle.dumps(payload))
    frame = load_prediction(p)
    assert frame.right is None and frame.left is None


def test_ordered_dict_admits_pairs_only(tmp_path: Path) -> None:
    """Admitting OrderedDict admits nothing else: a payload hidden in its items is still refused."""
    p = tmp_path / "x.pkl"
    p.write_bytes(pickle.dumps(OrderedDict(pred_output_list=[os.getcwd])))
    with pytest.raises(UnsafePickleError, match="posix.getcwd|os.getcwd"):
        safe_load(p)


def test_truncated_and_schema_violations_name_file_and_key(tmp_path: Path) -> None:
    good = pickle.dumps(mocap_dict("f.jpg", hand_prediction((1.0, 1.0), 1.0, (0, 0), np.zeros(3)), None))
    p = tmp_path / "00007_prediction_result.pkl"
    p.write_bytes(good[: len(good) // 2])
    with pytest.raises(FrankMocapError, match=r"00007_prediction_result\.pkl: truncated or corrupt pickle"):
        load_prediction(p)
    for key, value, msg in [
        ("pred_camera", np.zeros(2, np.float32), r"\['right_hand'\]\['pred_camera'\]: shape \(2,\), expected \(3,\)"),
        ("pred_joints_img", np.full((21, 3), np.nan, np.float32), r"\['pred_joints_img'\]: contains NaN"),
        ("bbox_scale_ratio", "big", r"\['bbox_scale_ratio'\]: expected a number"),
        ("pred_hand_pose", [0.0] * 48, r"\['pred_hand_pose'\]: expected a numeric numpy array, got list"),
    ]:
        hand = hand_prediction((1.0, 1.0), 1.0, (0, 0), np.zeros(3))
        hand[key] = value
        p.write_bytes(pickle.dumps(mocap_dict("f.jpg", hand, None)))
        with pytest.raises(FrankMocapError, match=msg):
            load_prediction(p)
    p.write_bytes(pickle.dumps({"pred_output_list": []}))
    with pytest.raises(FrankMocapError, match="'pred_output_list' must be a non-empty list"):
        load_prediction(p)


def test_both_namings_map_to_epic_frames(tmp_path: Path) -> None:
    hand = hand_prediction((10.0, 10.0), 1.0, (0, 0), np.zeros(3))
    write_mocap(tmp_path, "P01_01", 5, "video", mocap_dict("00004.jpg", hand, None))
    write_mocap(tmp_path, "P01_02", 5, "epic", mocap_dict("frame_0000000005.jpg", None, hand))
    assert detect_naming(tmp_path / "P01_01" / "mocap") == "video"
    assert detect_naming(tmp_path / "P01_02" / "mocap") == "epic"
    assert detect_naming(tmp_path / "P09_09" / "mocap") is None
    assert pickle_path(tmp_path, "P01_01", 5, "video").name == "00004_prediction_result.pkl"
    assert pickle_path(tmp_path, "P01_02", 5, "epic").name == "frame_0000000005_prediction_result.pkl"
    assert pickle_path(tmp_path, "P01_01", 100001, "video").name == "100000_prediction_result.pkl"
    assert load_prediction(pickle_path(tmp_path, "P01_02", 5, "epic")).right is None  # left-hand-only pickle
    write_mocap(tmp_path, "P01_01", 6, "epic", mocap_dict("x.jpg", hand, None))
    with pytest.raises(FrankMocapError, match="mixes video-frame"):
        detect_naming(tmp_path / "P01_01" / "mocap")


@pytest.mark.parametrize("left", [False, True])
def test_palm_pose_matches_the_definition(tmp_path: Path, left: bool) -> None:
    rotvec = np.array([0.3, -0.5, 0.9])
    hand = hand_prediction((300.0, 90.0), 0.8, (0.12, -0.07), rotvec, crop=150.0, left=left)
    p = write_mocap(tmp_path, "P01_01", 1, "video", mocap_dict("x.jpg", None if left else hand, hand if left else None))
    frame = load_prediction(p)
    obs = frame.left if left else frame.right
    h = palm_pose(obs, W, H)
    assert np.allclose(h[:5], [300 / W, 90 / H, 0.8 * 150 / W, 0.12, -0.07], atol=1e-5)
    assert angle_deg(exp_so3(h[5:]), exp_so3(rotvec)) < 1e-3
    # a homography that shifts by (-20, +10) px moves the palm, not the scale or rotation
    shift = np.array([[1, 0, -20], [0, 1, 10], [0, 0, 1.0]])
    h2 = palm_pose(obs, W, H, homography=shift, cam_rotation=exp_so3(np.array([0, 0, 0.1])))
    assert np.allclose(h2[:2], [280 / W, 100 / H], atol=1e-5) and np.isclose(h2[2], h[2])
    assert np.isclose(angle_deg(exp_so3(h2[5:]), exp_so3(h[5:])), np.degrees(0.1), atol=1e-3)


def test_mirror_pose_is_an_involution_and_mirrors_rotation() -> None:
    h = np.array([0.3, 0.6, 0.4, 0.1, -0.2, 0.3, -0.5, 0.9])
    m = mirror_pose(h)
    assert np.allclose(mirror_pose(m), h)
    flip = np.diag([-1.0, 1, 1])
    assert angle_deg(exp_so3(m[5:]), flip @ exp_so3(h[5:]) @ flip) < 1e-6
    assert np.isclose(m[0], 0.7) and np.isclose(m[3], -0.1)
