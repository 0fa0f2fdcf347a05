"""The paper's palm pose h_t from one FrankMocap hand (docs/formats.md, last section).

.. math::
    (x_t, y_t) = \\mathcal{H}_{1\\leftarrow t}(\\bar u, \\bar v) / (W, H), \\quad
    s_t = s^{raw}_t \\cdot \\mathrm{crop}_t / W, \\quad (tx_t, ty_t) = (tx, ty)^{raw}_t, \\quad
    (α, β, γ)_t = \\log(R_{1\\leftarrow t} \\exp(w_t))

with (ū, v̄) the mean of image joints 0, 5, 9, 13, 17 (wrist and the four finger
roots), crop = 224 / bbox_scale_ratio, H_{1←t} the ego-motion homography from
frame t to frame 1 (identity without compensation) and R_{1←t} the camera
rotation it implies (identity unless intrinsics are known).

Left hands: FrankMocap predicts them on a mirrored crop and *un-mirrors its
outputs* before saving (camera tx, joint x and the y/z axis-angle components
flip sign), so a pickle's left hand is already in image coordinates and is used
as is. :func:`mirror_pose` maps a left-hand pose to the right-hand frame (x → 1−x,
tx → −tx, (α, β, γ) → (α, −β, −γ)) for hand-agnostic labels.
"""

from __future__ import annotations

import numpy as np

from palmcast.geometry import exp_so3, log_so3
from palmcast.hands.frankmocap import HandObservation

PALM_JOINTS = (0, 5, 9, 13, 17)


def palm_centre_px(obs: HandObservation) -> np.ndarray:
    """Palm centre (2,) in image pixels: mean of joints 0, 5, 9, 13, 17."""
    return obs.joints_img[list(PALM_JOINTS), :2].mean(axis=0)


def apply_homography(h: np.ndarray, pt: np.ndarray) -> np.ndarray:
    """Map pixel(s) (..., 2) through a 3×3 homography."""
    p = np.concatenate([pt, np.ones(pt.shape[:-1] + (1,))], axis=-1) @ np.asarray(h).T  # (..., 3)
    return p[..., :2] / p[..., 2:3]


def palm_pose(obs: HandObservation, width: int, height: int, homography: np.ndarray | None = None,
              cam_rotation: np.ndarray | None = None) -> np.ndarray:
    """h_t = (x, y, s, tx, ty, α, β, γ) (8,) float64 of one hand, in frame-1 image/camera."""
    uv = palm_centre_px(obs)
    if homography is not None:
        uv = apply_homography(homography, uv)
    rot = exp_so3(obs.global_orient)  # (3, 3) hand rotation in frame-t camera axes
    if cam_rotation is not None:
        rot = np.asarray(cam_rotation) @ rot  # R_{1<-t} R_t: into frame-1 camera axes
    return np.array([
        uv[0] / width,
        uv[1] / height,
        obs.camera[0] * obs.crop / width,
        obs.camera[1],
        obs.camera[2],
        *log_so3(rot),
    ])  # fmt: skip


def mirror_pose(h: np.ndarray) -> np.ndarray:
    """Mirror poses (..., 8) about the image's vertical centre line (an involution).

    A mirror M = diag(−1, 1, 1) acts on rotations as M R M = R((w_x, −w_y, −w_z)).
    """
    out = np.array(h, dtype=np.float64, copy=True)
    out[..., 0] = 1.0 - out[..., 0]
    out[..., 3] = -out[..., 3]
    out[..., 6:8] = -out[..., 6:8]
    return out
