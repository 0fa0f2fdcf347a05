"""Tiny EPIC-KITCHENS / FrankMocap fixtures in the real formats, written by the tests.

Videos encode each frame's 0-based index as a 12-bit block code (readable after
lossy compression) over a textured background, so a test can tell which frame a
reader returned. Pickles follow docs/formats.md key for key.
"""

from __future__ import annotations

import csv
import io
import pickle
import tarfile
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from palmcast.data.epic import FULL_COLUMNS, TEST_COLUMNS, VIDEO_INFO_COLUMNS

BITS = 12
BLOCK = 8


def frame_image(index: int, width: int = 160, height: int = 96, seed: int = 0) -> np.ndarray:
    """RGB (H, W, 3) frame whose top row of blocks spells ``index`` in binary; a moving texture below."""
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 200, size=(height // 8 + 1, width // 8 + 1, 3), dtype=np.uint8)
    img = cv2.resize(base, (width + 64, height), interpolation=cv2.INTER_LINEAR)
    shift = (index * 2) % 64
    img = np.ascontiguousarray(img[:, shift : shift + width])
    for b in range(BITS):
        value = 255 if (index >> b) & 1 else 0
        img[0:BLOCK, b * BLOCK : (b + 1) * BLOCK] = value
    return img


def decode_index(img: np.ndarray) -> int:
    """Inverse of :func:`frame_image`'s block code."""
    gray = img.mean(axis=2)
    return sum(1 << b for b in range(BITS) if gray[2 : BLOCK - 2, b * BLOCK + 2 : (b + 1) * BLOCK - 2].mean() > 128)


def fps_fraction(fps: float) -> Fraction:
    """59.94 -> 60000/1001, 29.97 -> 30000/1001, 50 -> 50."""
    for den in (1, 1001):
        num = round(fps * den)
        if abs(num / den - fps) < 1e-3:
            return Fraction(num, den)
    return Fraction(fps).limit_denominator(1001)


def write_video(path: Path, n_frames: int, fps: float, codec: str = "libx264", size: tuple[int, int] = (160, 96),
                gop: int = 250, bframes: int = 2) -> list[np.ndarray]:
    """Write an MP4 with PyAV (``libx264``, ``mpeg4``) or OpenCV (``mp4v``); return the frames written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = size
    frames = [frame_image(i, w, h) for i in range(n_frames)]
    if codec == "mp4v":
        out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps_fraction(fps)), (w, h))
        for f in frames:
            out.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        out.release()
        return frames
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=fps_fraction(fps))
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.gop_size = gop
        if codec == "libx264":
            s.options = {"bf": str(bframes), "crf": "18", "preset": "ultrafast" if bframes == 0 else "fast"}
        else:
            s.bit_rate = 2_000_000
            s.codec_context.max_b_frames = bframes
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return frames


def jpeg(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


def write_rgb_frames(target: Path, n_frames: int, as_tar: bool, size: tuple[int, int] = (160, 96),
                     extra_members: dict[str, bytes] | None = None) -> list[np.ndarray]:
    """EPIC ``rgb_frames``: a tar (members ``./frame_%010d.jpg``) or a folder; frames are 1-based."""
    frames = [frame_image(i, *size) for i in range(n_frames)]
    if as_tar:
        target.parent.mkdir(parents=True, exist_ok=True)
        with tarfile.open(target, "w") as tar:
            items = [(f"./frame_{i + 1:010d}.jpg", jpeg(f)) for i, f in enumerate(frames)]
            items += list((extra_members or {}).items())
            for name, data in items:
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
    else:
        target.mkdir(parents=True, exist_ok=True)
        for i, f in enumerate(frames):
            (target / f"frame_{i + 1:010d}.jpg").write_bytes(jpeg(f))
    return frames


def timestamp(seconds: float, digits: int = 2) -> str:
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{int(h):02d}:{int(m):02d}:{s:0{3 + digits}.{digits}f}"


def segment_row(nid: str, video: str, start_frame: int, stop_frame: int, fps: float, verb: str = "open",
                noun: str = "drawer", narration_ts: str | None = None) -> dict[str, str]:
    return {
        "narration_id": nid,
        "participant_id": video.split("_")[0],
        "video_id": video,
        "narration_timestamp": timestamp(start_frame / fps, 3) if narration_ts is None else narration_ts,
        "start_timestamp": timestamp(start_frame / fps),
        "stop_timestamp": timestamp(stop_frame / fps),
        "start_frame": str(start_frame),
        "stop_frame": str(stop_frame),
        "narration": f"{verb} {noun}",
        "verb": verb,
        "verb_class": {"open": "3", "close": "4", "move": "9", "take": "0"}.get(verb, "1"),
        "noun": noun,
        "noun_class": {"drawer": "8", "door": "3", "bowl": "17"}.get(noun, "1"),
        "all_nouns": f"['{noun}']",
        "all_noun_classes": "[8]",
    }


def write_csv(path: Path, rows: list[dict[str, str]], columns: tuple[str, ...] = FULL_COLUMNS) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def write_video_info(path: Path, videos: dict[str, tuple[int, float, tuple[int, int]]]) -> None:
    """videos: {video_id: (n_frames, fps, (W, H))}."""
    rows = [
        {"video_id": v, "duration": f"{n / fps:.6f}", "fps": repr(float(fps_fraction(fps))),
         "resolution": f"{wh[0]}x{wh[1]}"}
        for v, (n, fps, wh) in videos.items()
    ]
    write_csv(path, rows, VIDEO_INFO_COLUMNS)


# --- FrankMocap -----------------------------------------------------------------------------

def canonical_joints() -> np.ndarray:
    """A plausible right hand (21, 3) in metres, origin at joint 5 (OpenPose order)."""
    j = np.zeros((21, 3))
    j[0] = [0.0, 0.09, 0.0]
    for f, x in enumerate([-0.045, -0.0, 0.02, 0.035, 0.05]):
        root = np.array([x, 0.0 if f else 0.05, 0.0])
        for k in range(4):
            j[1 + 4 * f + k] = root + [0.0, -0.025 * k, 0.002 * k]
    j[5] = 0.0
    return (j - j[5]).astype(np.float32)


PALM = [0, 5, 9, 13, 17]


def hand_prediction(palm_px: tuple[float, float], s: float, t: tuple[float, float], rotvec: np.ndarray,
                    crop: float = 120.0, left: bool = False) -> dict:
    """A detected hand dict whose palm centre projects to ``palm_px`` (docs/formats.md projection)."""
    r = Rotation.from_rotvec(rotvec).as_matrix()
    joints = canonical_joints().astype(np.float64)
    if left:
        joints[:, 0] *= -1
    joints = joints @ r.T  # (21, 3)
    palm = joints[PALM].mean(axis=0)
    tl = np.asarray(palm_px) - crop / 2 * (1 + s * (palm[:2] + np.asarray(t)))
    img = np.empty((21, 3))
    img[:, 0] = tl[0] + crop / 2 * (1 + s * (joints[:, 0] + t[0]))
    img[:, 1] = tl[1] + crop / 2 * (1 + s * (joints[:, 1] + t[1]))
    img[:, 2] = joints[:, 2] * s * crop / 2
    pose = np.zeros((1, 48), np.float32)
    pose[0, :3] = rotvec
    return {
        "pred_camera": np.array([s, t[0], t[1]], np.float32),
        "pred_joints_smpl": joints.astype(np.float32),
        "pred_joints_img": img.astype(np.float32),
        "pred_hand_pose": pose,
        "pred_hand_betas": np.zeros((1, 10), np.float32),
        "bbox_top_left": tl.astype(np.float32),
        "bbox_scale_ratio": np.float64(224.0 / crop),
        "img_cropped": np.zeros((8, 8, 3), np.uint8),
        "faces": np.zeros((4, 3), np.int64),
    }


def mocap_dict(image_path: str, right: dict | None, left: dict | None) -> dict:
    """The top-level FrankMocap hand-demo pickle; an undetected hand is ``{}``."""
    def bbox(hand: dict | None) -> np.ndarray | None:
        ratio = (hand or {}).get("bbox_scale_ratio")
        if not isinstance(ratio, float | np.floating) or "bbox_top_left" not in hand:
            return None
        crop = 224.0 / float(ratio)
        return np.array([*hand["bbox_top_left"], crop, crop], np.float32)

    return {
        "demo_type": "hand",
        "smpl_type": "smplx",
        "image_path": image_path,
        "body_bbox_list": [None],
        "hand_bbox_list": [{"left_hand": bbox(left), "right_hand": bbox(right)}],
        "save_mesh": False,
        "pred_output_list": [{"left_hand": left or {}, "right_hand": right or {}}],
    }


def pickle_name(frame: int, naming: str) -> str:
    """``video``: 0-based ``{N-1:05d}``; ``epic``: ``frame_{N:010d}`` (docs/formats.md)."""
    stem = f"{frame - 1:05d}" if naming == "video" else f"frame_{frame:010d}"
    return f"{stem}_prediction_result.pkl"


def write_mocap(root: Path, video_id: str, frame: int, naming: str, payload: dict) -> Path:
    path = root / video_id / "mocap" / pickle_name(frame, naming)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(payload, protocol=4))
    return path


class _RunsCommand:
    """Unpickling this calls os.system: the malicious pickle a loader must refuse."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        import os

        return (os.system, (f"touch {self.marker}",))


def malicious_pickle(marker: Path) -> bytes:
    """A FrankMocap-shaped pickle whose hand dict would run ``touch marker`` when loaded."""
    payload = mocap_dict("x.jpg", {"pred_camera": _RunsCommand(marker)}, None)
    return pickle.dumps(payload, protocol=4)


__all__ = [
    "TEST_COLUMNS",
    "decode_index",
    "frame_image",
    "hand_prediction",
    "malicious_pickle",
    "mocap_dict",
    "pickle_name",
    "segment_row",
    "write_csv",
    "write_mocap",
    "write_rgb_frames",
    "write_video",
    "write_video_info",
]
