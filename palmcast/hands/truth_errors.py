"""Label quality against the smoke world's ground truth, in pixels and degrees.

Reads the synthesize stage's ``truth/<video_id>/`` arrays (indexed by 0-based
frame): ``palm_world`` (N, 3), ``palm_rot_world`` (N, 3, 3), ``palm_cam`` (N, 3),
``palm_rot_cam`` (N, 3, 3), ``joints_cam`` (N, 21, 3), ``cam_to_world`` (N, 4, 4,
OpenCV camera axes), ``K.npy`` and ``video.json`` (hand side, width, height).

The label h_t lives in the *first* frame's camera, so its truth is the palm at
time t seen by camera 1:

.. math:: \\tilde p = K R_1^\\top (P_t - c_1), \\quad R^{(1)}_t = R_1^\\top R^{world}_t,
          \\quad s_t = 2 f_x / (Z_{5,t} W)

(Z_{5,t}: depth of joint 5, the weak-perspective reference). Errors are also
given against each frame's own camera (``per_frame``: what a detector sees) and
the camera's own motion is reported (``camera_motion_px``) so ego-motion
compensation can be judged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from palmcast.errors import PalmcastError
from palmcast.geometry import angle_deg, exp_so3

_ARRAYS = ("palm_world", "palm_rot_world", "palm_cam", "palm_rot_cam", "joints_cam", "cam_to_world")


class TruthError(PalmcastError, ValueError):
    """A ground-truth folder that is missing or malformed."""


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values)
    return {"n": int(a.size), "median": round(float(np.median(a)), 4), "mean": round(float(a.mean()), 4),
            "p90": round(float(np.percentile(a, 90)), 4), "max": round(float(a.max()), 4)}


def _load(truth_root: Path, video_id: str) -> dict:
    d = Path(truth_root) / video_id
    try:
        meta = json.loads((d / "video.json").read_text())
        out = {k: np.load(d / f"{k}.npy", allow_pickle=False) for k in _ARRAYS}
        out["K"] = np.load(d / "K.npy", allow_pickle=False)
    except (OSError, ValueError) as e:
        raise TruthError(f"{d}: ground truth unreadable ({e})") from None
    out["meta"] = meta
    return out


def _project(k: np.ndarray, p: np.ndarray) -> np.ndarray:
    return (k @ p)[:2] / p[2]


def truth_errors(trajectories: np.ndarray, valid: np.ndarray, rows: list[dict[str, str]], truth_root: Path) -> dict:
    """Error summaries of labels (N, T, 8) against truth; ``valid`` (N, T) selects detected frames."""
    cache: dict[str, dict] = {}
    px1, pxf, deg1, degf, scale, motion = [], [], [], [], [], []
    px_interp: list[float] = []
    mismatch = 0
    for n, row in enumerate(rows):
        vid = row["video_id"]
        if vid not in cache:
            cache[vid] = _load(truth_root, vid)
        tr = cache[vid]
        if tr["meta"].get("hand") not in (None, row.get("hand")):
            mismatch += 1
            continue
        sx = tr["meta"]["width"] / int(row["width"])
        sy = tr["meta"]["height"] / int(row["height"])
        k = tr["K"]
        frames = [int(f) - 1 for f in row["frame_numbers"].split(";")]
        cam1 = tr["cam_to_world"][frames[0]]
        r1, c1 = cam1[:3, :3], cam1[:3, 3]
        for t, f in enumerate(frames):
            h = trajectories[n, t].astype(np.float64)
            uv = np.array([h[0] * int(row["width"]) * sx, h[1] * int(row["height"]) * sy])
            true1 = _project(k, r1.T @ (tr["palm_world"][f] - c1))
            truef = _project(k, tr["palm_cam"][f])
            if not valid[n, t]:
                px_interp.append(float(np.linalg.norm(uv - true1)))
                continue
            px1.append(float(np.linalg.norm(uv - true1)))
            pxf.append(float(np.linalg.norm(uv - truef)))
            motion.append(float(np.linalg.norm(true1 - truef)))
            rot = exp_so3(h[5:])
            deg1.append(float(angle_deg(rot, r1.T @ tr["palm_rot_world"][f])))
            degf.append(float(angle_deg(rot, tr["palm_rot_cam"][f])))
            s_true = 2 * k[0, 0] / (tr["joints_cam"][f, 5, 2] * tr["meta"]["width"])
            scale.append(abs(float(h[2] * int(row["width"]) / tr["meta"]["width"] / s_true) - 1.0))
    return {
        "clips": len(rows) - mismatch,
        "hand_mismatch": mismatch,
        "palm_px_frame1": _stats(px1),
        "palm_px_per_frame": _stats(pxf),
        "palm_px_interpolated_frame1": _stats(px_interp),
        "rot_deg_frame1": _stats(deg1),
        "rot_deg_per_frame": _stats(degf),
        "scale_rel_error": _stats(scale),
        "camera_motion_px": _stats(motion),
    }
