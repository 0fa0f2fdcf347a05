"""FrankMocap hand-demo pickles (``--save_pred_pkl``) computed from true hand joints, with realistic noise.

Given the 21 true joints in the OpenCV camera frame ``J`` (21, 3), the true
canonical hand rotation ``R`` (camera axes) and intrinsics ``K``, the writer
plays FrankMocap's part (docs/formats.md):

- the detector box is the joints' pixel bounding box, enlarged and jittered;
  the crop is the square of side ``crop`` around its centre, ``ratio = 224/crop``;
- the 3D joints get noise ``σ_joint`` (m) and the reference point (joint 5) a
  depth error ``σ_depth`` (relative); with ``P`` the noisy joint 5, depth
  ``Z0 = P_z``, ``s = 2 fx / (Z0 · crop)``, ``tx = P_x − (c_x − cx)·Z0/fx``,
  ``ty = P_y − (c_y − cy)·Z0/fy`` (crop centre ``c``), so the format's inverse
  ``Tx = tx + (c_x − cx)·Z0/fx`` gives ``P`` back;
- ``pred_joints_smpl = J̃ − J̃_5`` (metres, camera axes, origin at joint 5);
- ``pred_joints_img``: ``u = tl_x + crop/2 · (1 + s·(X + tx))`` (and v), the
  weak-perspective projection FrankMocap itself uses; ``z = s · crop/2 · Z``;
- ``pred_hand_pose[:, :3] = log(R · exp(ε))``, ``ε ~ N(0, σ_rot²)``; the finger
  part is an approximate MANO pose (``human_hand.finger_pose_mano``);
- an undetected hand is ``{}`` in ``pred_output_list`` and ``None`` in
  ``hand_bbox_list``.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from palmcast.synth.errors import SynthError

__all__ = [
    "CROP_SIZE",
    "MocapNoise",
    "hand_prediction",
    "pickle_name",
    "prediction_dict",
    "write_pickle",
]

CROP_SIZE = 224


@dataclass(frozen=True)
class MocapNoise:
    """Noise levels of the synthetic hand tracker (all parameters of the stage)."""

    joint_sigma: float = 0.004  # m, per joint and axis
    depth_sigma: float = 0.03  # relative error of the hand's depth
    rot_sigma: float = 0.06  # rad, global rotation
    bbox_jitter: float = 0.05  # relative jitter of the detector box
    dropout: float = 0.04  # probability a visible hand is not detected

    def __post_init__(self) -> None:
        for name in ("joint_sigma", "depth_sigma", "rot_sigma", "bbox_jitter"):
            if getattr(self, name) < 0:
                raise SynthError(
                    f"frankmocap.py: MocapNoise.{name}={getattr(self, name)} must be >= 0"
                )
        if not 0.0 <= self.dropout < 1.0:
            raise SynthError(f"frankmocap.py: MocapNoise.dropout={self.dropout} must be in [0, 1)")


def pickle_name(frame: int, naming: str) -> str:
    """FrankMocap's file name for EPIC frame ``frame`` (1-based): ``video`` → ``{frame-1:05d}``, ``epic`` → ``frame_{frame:010d}``."""
    if naming == "video":
        return f"{frame - 1:05d}_prediction_result.pkl"
    if naming == "epic":
        return f"frame_{frame:010d}_prediction_result.pkl"
    raise SynthError(f"frankmocap.py: naming {naming!r}; valid: video, epic")


def image_name(frame: int, naming: str) -> str:
    """The input image FrankMocap would have read for this frame."""
    return f"{frame - 1:05d}.jpg" if naming == "video" else f"frame_{frame:010d}.jpg"


def _rotvec(r: np.ndarray) -> np.ndarray:
    v, _ = cv2.Rodrigues(np.asarray(r, np.float64))
    return v.reshape(3)


def _rotmat(v: np.ndarray) -> np.ndarray:
    m, _ = cv2.Rodrigues(np.asarray(v, np.float64).reshape(3, 1))
    return m


# A fixed triangulation over the 21 joints (palm fan + finger strips), standing in for MANO's faces.
_FACES = np.array(
    [[0, 1, 5], [0, 5, 9], [0, 9, 13], [0, 13, 17], [1, 2, 5]]
    + [
        [b + k, b + k + 1, (b + 4 if b < 17 else b - 4) + k]
        for b in (1, 5, 9, 13, 17)
        for k in range(3)
    ],
    dtype=np.int32,
)


def hand_prediction(
    joints_cam: np.ndarray,
    rot_cam: np.ndarray,
    k: np.ndarray,
    image_bgr: np.ndarray,
    finger_pose: np.ndarray,
    betas: np.ndarray,
    noise: MocapNoise,
    rng: np.random.Generator,
) -> tuple[dict[str, Any], np.ndarray]:
    """One detected hand's FrankMocap dict and its detector box (xywh, float32 (4,))."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    j = np.asarray(joints_cam, np.float64)  # (21, 3)
    uv = j[:, :2] / j[:, 2:3] * np.array([fx, fy]) + np.array([cx, cy])  # (21, 2) true pixels
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    centre = (lo + hi) / 2 + rng.normal(0, noise.bbox_jitter, 2) * (hi - lo).max()
    side = max(float((hi - lo).max()), 8.0) * (1.15 + noise.bbox_jitter * rng.standard_normal())
    bbox = np.array([centre[0] - side / 2, centre[1] - side / 2, side, side], np.float32)
    crop = side * 1.3  # FrankMocap pads the detector box before cropping
    tl = centre - crop / 2
    ratio = CROP_SIZE / crop
    jn = j + rng.normal(0, noise.joint_sigma, j.shape)  # noisy 3D joints (21, 3)
    p = jn[5].copy()
    p *= 1.0 + noise.depth_sigma * rng.standard_normal()  # depth error along the viewing ray
    z0 = p[2]
    s = 2.0 * fx / (z0 * crop)
    c = tl + crop / 2
    tx = p[0] - (c[0] - cx) * z0 / fx
    ty = p[1] - (c[1] - cy) * z0 / fy
    local = (
        jn - jn[5]
    )  # (21, 3) origin at joint 5; the depth error moves the whole hand along the ray
    u = tl[0] + crop / 2 * (1 + s * (local[:, 0] + tx))
    v = tl[1] + crop / 2 * (1 + s * (local[:, 1] + ty))
    zimg = s * crop / 2 * local[:, 2]
    r_noisy = np.asarray(rot_cam, np.float64) @ _rotmat(rng.normal(0, noise.rot_sigma, 3))
    pose = np.concatenate([_rotvec(r_noisy), np.asarray(finger_pose, np.float64)])[None]  # (1, 48)
    m = np.array([[ratio, 0.0, -tl[0] * ratio], [0.0, ratio, -tl[1] * ratio]])
    crop_img = cv2.warpAffine(
        image_bgr, m, (CROP_SIZE, CROP_SIZE), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0)
    )
    hand = {
        "pred_vertices_smpl": None,
        "pred_joints_smpl": local.astype(np.float32),
        "faces": _FACES.copy(),
        "bbox_scale_ratio": float(ratio),
        "bbox_top_left": tl.astype(np.float32),
        "pred_camera": np.array([s, tx, ty], np.float32),
        "img_cropped": crop_img.astype(np.uint8),
        "pred_hand_pose": pose.astype(np.float32),
        "pred_hand_betas": np.asarray(betas, np.float32).reshape(1, 10),
        "pred_joints_img": np.stack([u, v, zimg], axis=1).astype(np.float32),
    }
    del hand["pred_vertices_smpl"]  # only with --save_mesh
    return hand, bbox


def prediction_dict(
    image_path: str, side: str, hand: dict[str, Any] | None, bbox: np.ndarray | None
) -> dict[str, Any]:
    """The top-level dict FrankMocap's hand demo pickles, with one hand (``side``) or none."""
    if side not in ("right", "left"):
        raise SynthError(f"frankmocap.py: hand side {side!r}; valid: right, left")
    mine = f"{side}_hand"
    boxes: dict[str, Any] = {"left_hand": None, "right_hand": None}
    outputs: dict[str, Any] = {"left_hand": {}, "right_hand": {}}
    if hand is not None:
        boxes[mine] = bbox
        outputs[mine] = hand
    return {
        "demo_type": "hand",
        "smpl_type": "smplx",
        "image_path": image_path,
        "body_bbox_list": [None],
        "hand_bbox_list": [boxes],
        "save_mesh": False,
        "pred_output_list": [outputs],
    }


def write_pickle(path: Path, obj: dict[str, Any]) -> int:
    """Write one prediction pickle (protocol 4, deterministic bytes); returns its size."""
    data = pickle.dumps(obj, protocol=4)
    Path(path).write_bytes(data)
    return len(data)
