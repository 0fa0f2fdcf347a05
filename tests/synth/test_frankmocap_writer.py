"""The FrankMocap writer inverts exactly without noise, and its pickles hold only what the format allows."""

from __future__ import annotations

import io

import numpy as np
import pytest

from palmcast.hands import frankmocap as fmr
from palmcast.synth import frankmocap as fmw
from palmcast.synth.cameras import intrinsics

NO_NOISE = fmw.MocapNoise(0.0, 0.0, 0.0, 0.0, 0.0)


def _hand(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    joints = np.array([0.02, -0.03, 0.5]) + rng.normal(0, 0.03, (21, 3))
    r, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return joints, r * np.sign(np.linalg.det(r))


def test_noise_free_prediction_inverts_to_the_true_joints() -> None:
    rng = np.random.default_rng(0)
    k = intrinsics(456, 256, 55.0)
    joints, rot = _hand(rng)
    img = np.zeros((256, 456, 3), np.uint8)
    h, bbox = fmw.hand_prediction(joints, rot, k, img, np.zeros(45), np.zeros(10), NO_NOISE, rng)
    s, tx, ty = h["pred_camera"].astype(float)
    crop = 224.0 / h["bbox_scale_ratio"]
    z0 = 2 * k[0, 0] / (s * crop)
    c = h["bbox_top_left"] + crop / 2
    t = np.array([tx + (c[0] - k[0, 2]) * z0 / k[0, 0], ty + (c[1] - k[1, 2]) * z0 / k[1, 1], z0])
    assert np.allclose(h["pred_joints_smpl"] + t, joints, atol=1e-5)
    # image joints: exact at joint 5 (the reference depth), weak-perspective close elsewhere
    uv = joints[:, :2] / joints[:, 2:] * k[0, 0] + k[:2, 2]
    assert np.allclose(h["pred_joints_img"][5, :2], uv[5], atol=1e-3)
    assert np.median(np.linalg.norm(h["pred_joints_img"][:, :2] - uv, axis=1)) < 3.0
    rv = h["pred_hand_pose"][0, :3].astype(float)
    import cv2

    assert np.allclose(cv2.Rodrigues(rv)[0], rot, atol=1e-5)
    assert bbox.shape == (4,)


def test_written_pickle_loads_with_the_restricted_loader(tmp_path) -> None:
    rng = np.random.default_rng(1)
    k = intrinsics(320, 180, 55.0)
    joints, rot = _hand(rng)
    h, bbox = fmw.hand_prediction(
        joints,
        rot,
        k,
        np.zeros((180, 320, 3), np.uint8),
        np.zeros(45),
        np.zeros(10),
        fmw.MocapNoise(),
        rng,
    )
    for side in ("right", "left"):
        path = tmp_path / f"{side}.pkl"
        fmw.write_pickle(path, fmw.prediction_dict("frames/x/00000.jpg", side, h, bbox))
        hands = fmr.load_prediction(path)
        assert (
            hands.hand(side) is not None
            and hands.hand("left" if side == "right" else "right") is None
        )
    fmw.write_pickle(tmp_path / "none.pkl", fmw.prediction_dict("x.jpg", "right", None, None))
    none = fmr.load_prediction(tmp_path / "none.pkl")
    assert none.right is None and none.left is None
    # nothing but containers, scalars and numpy arrays: no class of ours leaks into the file
    data = (tmp_path / "right.pkl").read_bytes()
    assert b"palmcast" not in data
    assert fmr.RestrictedUnpickler(io.BytesIO(data), "right.pkl").load()["demo_type"] == "hand"


def test_noise_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="dropout"):
        fmw.MocapNoise(dropout=1.0)
    with pytest.raises(ValueError, match="joint_sigma"):
        fmw.MocapNoise(joint_sigma=-1.0)
