"""A small EPIC-KITCHENS-100 + FrankMocap download in the real layouts, for the `paper` profile's test.

Under ``<root>/data``: ``epic/P01/videos/P01_01.MP4`` (59.94 fps), ``epic/P02/videos/P02_101.MP4``
(50 fps, an extension video), ``epic/P03/rgb_frames/P03_01/frame_%010d.jpg`` (no video: a mixed
download), the annotation CSVs (train, validation, 8-column test, video_info) and, once the clip
stage has listed the frames it needs, ``frankmocap/<video>/mocap/*_prediction_result.pkl`` written
the way upstream's ``save_pred_to_pkl`` writes them: an OrderedDict, ``{}`` for an undetected hand
and ``None`` in ``hand_bbox_list``, an int32 crop corner and a numpy float64 ratio.

The scene is a texture the camera pans over, with a skin-coloured hand moving on it; the pickles put
the hand where it is drawn.
"""

from __future__ import annotations

import math
import pickle
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from palmcast.data.epic import TEST_COLUMNS
from tests.fixtures_epic import (
    fps_fraction,
    hand_prediction,
    jpeg,
    pickle_name,
    segment_row,
    write_csv,
    write_video_info,
)

W, H = 160, 96
# video_id -> (frames, fps, source, FrankMocap naming)
VIDEOS = {
    "P01_01": (420, 59.94, "videos", "video"),
    "P02_101": (350, 50.0, "videos", "epic"),
    "P03_01": (420, 59.94, "rgb_frames", "epic"),
}
# (narration_id, video, start_frame, verb, noun); the paper profile keeps open/close/move/put/take of
# drawer/cupboard/door/oven/bowl
TRAIN = [
    ("P01_01_0", "P01_01", 10, "open", "drawer"), ("P01_01_1", "P01_01", 150, "close", "cupboard"),
    ("P01_01_2", "P01_01", 280, "take", "bowl"), ("P01_01_3", "P01_01", 60, "wash", "plate"),
    ("P01_01_4", "P01_01", 90, "open", "fridge"), ("P02_101_0", "P02_101", 5, "put", "bowl"),
    ("P02_101_1", "P02_101", 110, "move", "door"), ("P02_101_2", "P02_101", 220, "open", "oven"),
    ("P04_01_0", "P04_01", 30, "open", "drawer"),  # in video_info, not downloaded: missing_video
]
VALIDATION = [
    ("P03_01_0", "P03_01", 20, "close", "drawer"), ("P03_01_1", "P03_01", 150, "take", "bowl"),
    ("P03_01_2", "P03_01", 280, "open", "cupboard"),
]
UNDETECTED = {("P01_01", 30), ("P03_01", 170)}  # sampled frames where FrankMocap finds no hand


def palm_px(frame: int) -> tuple[float, float]:
    """Where the hand's palm is drawn in (1-based) frame ``frame``: a slow loop over the image."""
    return 80 + 30 * math.sin(frame / 50), 50 + 12 * math.cos(frame / 40)


def frame_image(frame: int) -> np.ndarray:
    """RGB (H, W, 3): a texture panned by 0.5 px per frame, with the hand drawn at ``palm_px``."""
    rng = np.random.default_rng(7)
    big = cv2.resize(rng.integers(0, 255, (40, 100, 3), dtype=np.uint8), (W + 300, H + 40),
                     interpolation=cv2.INTER_CUBIC)
    m = np.float32([[1, 0, -20 - 0.5 * frame], [0, 1, -20]])
    img = cv2.warpAffine(big, m, (W, H))
    u, v = palm_px(frame)
    cv2.ellipse(img, (round(u), round(v)), (9, 12), 0, 0, 360, (224, 172, 140), -1)
    return img


def write_mp4(path: Path, n: int, fps: float) -> None:
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps_fraction(fps))
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        s.options = {"crf": "16", "preset": "ultrafast", "g": "60"}
        for i in range(n):
            for p in s.encode(av.VideoFrame.from_ndarray(frame_image(i + 1), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def write_epic(data: Path) -> None:
    """Videos, rgb_frames and annotations under ``data`` (``data/epic``, ``data/epic-annotations``)."""
    for vid, (n, fps, source, _) in VIDEOS.items():
        base = data / "epic" / vid.split("_")[0] / source
        if source == "videos":
            write_mp4(base / f"{vid}.MP4", n, fps)
        else:
            (base / vid).mkdir(parents=True, exist_ok=True)
            for i in range(1, n + 1):
                (base / vid / f"frame_{i:010d}.jpg").write_bytes(jpeg(frame_image(i)))
    ann = data / "epic-annotations"
    info = {v: (n, fps, (W, H)) for v, (n, fps, _, _) in VIDEOS.items()} | {"P04_01": (400, 59.94, (W, H))}
    write_video_info(ann / "EPIC_100_video_info.csv", info)

    def rows(spec: list) -> list[dict[str, str]]:
        out = []
        for nid, vid, start, verb, noun in spec:
            fps = info[vid][1]
            out.append(segment_row(nid, vid, start, start + 130, fps, verb, noun,
                                   narration_ts="" if nid == "P02_101_1" else None))
        return out

    write_csv(ann / "EPIC_100_train.csv", rows(TRAIN))
    write_csv(ann / "EPIC_100_validation.csv", rows(VALIDATION))
    write_csv(ann / "EPIC_100_test_timestamps.csv",
              rows([("P05_01_0", "P01_01", 40, "", ""), ("P05_01_1", "P01_01", 200, "", "")]), TEST_COLUMNS)


def upstream_hand(frame: int) -> dict:
    """One detected right hand in upstream's dtypes: int32 crop corner, float64 ratio, float32 arrays."""
    crop = 40
    hand = hand_prediction(palm_px(frame), 1.6, (0.0, 0.0), np.array([0.3, -0.2 + frame / 1000, 0.1]), crop=crop)
    tl = np.round(hand["bbox_top_left"]).astype(np.int32)  # upstream crops on integer pixels
    hand["pred_joints_img"][:, :2] += tl - hand["bbox_top_left"]
    hand["bbox_top_left"] = tl
    hand["bbox_scale_ratio"] = np.float64(224 / crop)
    hand["faces"] = np.zeros((1538, 3), np.int64)
    hand["img_cropped"] = np.zeros((224, 224, 3), np.uint8)
    order = ["pred_joints_smpl", "faces", "bbox_scale_ratio", "bbox_top_left", "pred_camera", "img_cropped",
             "pred_hand_pose", "pred_hand_betas", "pred_joints_img"]
    return {k: hand[k] for k in order}


def upstream_pickle(image_path: str, right: dict | None) -> bytes:
    """Bytes of one ``*_prediction_result.pkl`` as upstream writes it (highest protocol)."""
    box = None if right is None else np.array([*right["bbox_top_left"], 30, 30], np.float32)
    saved = OrderedDict()
    saved["demo_type"] = "hand"
    saved["smpl_type"] = "smplx"
    saved["image_path"] = image_path
    saved["body_bbox_list"] = [None]
    saved["hand_bbox_list"] = [{"left_hand": None, "right_hand": box}]
    saved["save_mesh"] = False
    saved["pred_output_list"] = [{"left_hand": {}, "right_hand": right if right is not None else {}}]
    return pickle.dumps(saved, protocol=pickle.HIGHEST_PROTOCOL)


def write_frankmocap(data: Path, hand_frames: Path) -> int:
    """Pickles for exactly the frames the clip stage listed (``clips/hand_frames/<video>.txt``)."""
    count = 0
    for lst in sorted(hand_frames.glob("*.txt")):
        vid = lst.stem
        naming = VIDEOS[vid][3]
        mocap = data / "frankmocap" / vid / "mocap"
        mocap.mkdir(parents=True, exist_ok=True)
        for frame in map(int, lst.read_text().split()):
            right = None if (vid, frame) in UNDETECTED else upstream_hand(frame)
            payload = upstream_pickle(f"/inputs/{vid}/{pickle_name(frame, naming).split('_prediction')[0]}.jpg", right)
            (mocap / pickle_name(frame, naming)).write_bytes(payload)
            count += 1
    return count
