"""A full-scale EPIC-KITCHENS-100 download without the videos, for the paper-profile rehearsal.

Writes, in the real formats (FORMATS.md):

- ``annotations/``: ``EPIC_100_train.csv`` (67,217 rows), ``EPIC_100_validation.csv`` (9,668),
  ``EPIC_100_test_timestamps.csv`` (13,092, 8 columns) over 700 videos, and
  ``EPIC_100_video_info.csv``. Durations are log-normal (median ~4 min, 10 s to 1 h as in the real
  file); fps 59.94 for PXX_NN, 50 for the extension videos PXX_1NN, a few at 29.97, 47.95 and 90;
  mostly 1920x1080. Verbs and nouns follow a long tail in which the paper's verbs (take, put, open,
  close, move) and nouns (drawer, cupboard, door, oven, bowl) have roughly EPIC's shares, with
  open/close mostly of drawer/cupboard/door/oven: estimates, not EPIC's own counts.
- ``epic/<P>/videos/<video>.MP4``: sparse files of ``duration x bytes_per_s`` bytes (EPIC's videos
  average about 2 MB/s); nothing is decoded from them.
- ``frankmocap/<video>/mocap/frame_%010d_prediction_result.pkl`` (:func:`write_pickles`): a pickle
  for every frame the clip stage lists, each a hard link to one of a few real-size pickles written
  as upstream writes them (OrderedDict, ``{}`` and ``None`` for the undetected hand, the 224x224
  crop), so file count and bytes read are realistic and the disk holds a few MB.
"""

from __future__ import annotations

import csv
import math
import os
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np

from palmcast.data.epic import FULL_COLUMNS, SPLIT_FILES, TEST_COLUMNS, VIDEO_INFO_FILE

ROWS = {"train": 67_217, "validation": 9_668, "test": 13_092}
VIDEOS = {"train": 495, "validation": 71, "test": 134}  # 700 videos, each in one split
PAPER_VERBS = {"take": 0.14, "put": 0.12, "open": 0.07, "close": 0.05, "move": 0.015}
PAPER_NOUNS = {"drawer": 0.025, "cupboard": 0.03, "door": 0.008, "oven": 0.005, "bowl": 0.025}
OPENABLE = ["drawer", "cupboard", "door", "oven"]  # what open/close act on half of the time
VERB_CLASS = {v: i for i, v in enumerate(["take", "put", "wash", "open", "close", "insert", "turn-on", "cut",
                                          "turn-off", "pour", "mix", "move"])}


def _vocab(named: dict[str, float], n_total: int, prefix: str) -> tuple[list[str], np.ndarray]:
    """Named words with their shares, the rest a Zipf tail of ``prefix-k`` words."""
    rest = n_total - len(named)
    tail = 1.0 / np.arange(1, rest + 1)
    tail *= (1.0 - sum(named.values())) / tail.sum()
    words = list(named) + [f"{prefix}{k}" for k in range(rest)]
    return words, np.concatenate([list(named.values()), tail])


def _ts(seconds: float, digits: int) -> str:
    h, rem = divmod(round(seconds, digits), 3600)  # round first: 59.999 s is 00:01:00.00, not 00:00:60.00
    m, s = divmod(rem, 60)
    return f"{int(h):02d}:{int(m):02d}:{s:0{3 + digits}.{digits}f}"


def _videos(rng: np.random.Generator) -> list[tuple[str, str, float, float, str]]:
    """(split, video_id, duration s, fps, resolution) for 700 videos over 37 participants."""
    out = []
    per_part: dict[tuple[int, bool], int] = {}
    for split, n in VIDEOS.items():
        for _ in range(n):
            p = int(rng.integers(1, 38))
            ext = bool(rng.random() < 0.4)  # EPIC-100's extension videos PXX_1NN at 50 fps
            k = per_part.get((p, ext), 0) + 1
            per_part[(p, ext)] = k
            vid = f"P{p:02d}_{100 + k if ext else k:02d}"
            fps = 50.0 if ext else float(rng.choice([60000 / 1001, 30000 / 1001, 48000 / 1001, 90.0],
                                                    p=[0.94, 0.03, 0.02, 0.01]))
            duration = float(np.clip(rng.lognormal(math.log(240.0), 1.15), 10.0, 3700.0))
            res = str(rng.choice(["1920x1080", "1280x720", "1920x1440"], p=[0.95, 0.03, 0.02]))
            out.append((split, vid, round(duration, 6), fps, res))
    return out


def write_annotations(root: Path, seed: int = 0) -> list[tuple[str, str, float, float, str]]:
    """The four CSVs under ``root``; returns the videos."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    videos = _videos(rng)
    with (root / VIDEO_INFO_FILE).open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["video_id", "duration", "fps", "resolution"])
        for _, vid, dur, fps, res in videos:
            w.writerow([vid, repr(dur), repr(fps), res])
    verbs, vp = _vocab(PAPER_VERBS, 97, "verb")
    nouns, np_ = _vocab(PAPER_NOUNS, 300, "noun")
    for split, n_rows in ROWS.items():
        mine = [v for v in videos if v[0] == split]
        weights = np.array([v[2] for v in mine])
        counts = rng.multinomial(n_rows, weights / weights.sum())
        full = split != "test"
        with (root / SPLIT_FILES[split]).open("w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(FULL_COLUMNS if full else TEST_COLUMNS)
            for (_, vid, dur, fps, _), n in zip(mine, counts, strict=True):
                starts = np.sort(rng.uniform(0, max(dur - 1.0, 0.5), n))
                for k, t0 in enumerate(starts):
                    t1 = min(dur, t0 + float(rng.lognormal(math.log(2.5), 0.7)))
                    f0 = max(1, math.floor(t0 * fps))
                    f1 = max(f0, math.floor(t1 * fps))
                    stamp = "" if rng.random() < 0.002 else _ts(t0, 3)  # a few empty narration_timestamps
                    row = [f"{vid}_{k}", vid.split("_")[0], vid, stamp, _ts(t0, 2), _ts(t1, 2), f0, f1]
                    if full:
                        verb = str(rng.choice(verbs, p=vp))
                        noun = str(rng.choice(OPENABLE)) if verb in ("open", "close") and rng.random() < 0.5 \
                            else str(rng.choice(nouns, p=np_))
                        row += [f"{verb} {noun}", verb, VERB_CLASS.get(verb, 20 + verbs.index(verb)), noun,
                                nouns.index(noun), f"['{noun}']", f"[{nouns.index(noun)}]"]
                    w.writerow(row)
    return videos


def write_sparse_videos(epic: Path, videos: list, bytes_per_s: float) -> int:
    """``epic/<P>/videos/<video>.MP4`` as sparse files of realistic size; returns the bytes they claim."""
    total = 0
    for _, vid, dur, _, _ in videos:
        path = epic / vid.split("_")[0] / "videos" / f"{vid}.MP4"
        path.parent.mkdir(parents=True, exist_ok=True)
        size = int(dur * bytes_per_s)
        with path.open("wb") as f:
            f.truncate(size)
        total += size
    return total


def _upstream_pickle(rng: np.random.Generator, detected: bool) -> bytes:
    """One hand-demo pickle as upstream writes it: the right hand detected (or not), no left hand."""
    right: dict = {}
    box = None
    if detected:
        crop = int(rng.integers(150, 400))
        tl = rng.integers(0, 1500, 2).astype(np.int32)
        joints = rng.normal(0, 0.03, (21, 3)).astype(np.float32)
        joints -= joints[5]
        right = {
            "pred_joints_smpl": joints, "faces": np.zeros((1538, 3), np.int64),
            "bbox_scale_ratio": np.float64(224 / crop), "bbox_top_left": tl,
            "pred_camera": np.array([rng.uniform(5, 9), 0.01, -0.02], np.float32),
            "img_cropped": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
            "pred_hand_pose": rng.normal(0, 0.3, (1, 48)).astype(np.float32),
            "pred_hand_betas": np.zeros((1, 10), np.float32),
            "pred_joints_img": np.concatenate([tl + crop / 2 + joints[:, :2] * 500, joints[:, 2:] * 100], 1
                                              ).astype(np.float32),
        }
        box = np.array([*tl, crop / 1.6, crop / 1.6], np.float32)
    saved = OrderedDict(demo_type="hand", smpl_type="smplx", image_path="/inputs/frame.jpg", body_bbox_list=[None],
                        hand_bbox_list=[{"left_hand": None, "right_hand": box}], save_mesh=False,
                        pred_output_list=[{"left_hand": {}, "right_hand": right}])
    return pickle.dumps(saved, protocol=pickle.HIGHEST_PROTOCOL)


def write_pickles(hands: Path, lists: dict[str, list[int]], seed: int = 0, distinct: int = 16) -> int:
    """A pickle (``epic`` naming) for every listed frame, hard links to ``distinct`` real-size ones
    (one in eight without a detection); returns the number of files."""
    from palmcast.data.frankmocap_names import pickle_name

    rng = np.random.default_rng(seed)
    pool = hands.parent / f".{hands.name}-pool"  # outside the input folder, on its filesystem (hard links)
    pool.mkdir(parents=True, exist_ok=True)
    sources = []
    for i in range(distinct):
        p = pool / f"{i}.pkl"
        p.write_bytes(_upstream_pickle(rng, detected=i % 8 != 7))
        sources.append(p)
    n = 0
    for vid, frames in sorted(lists.items()):
        mocap = hands / vid / "mocap"
        mocap.mkdir(parents=True, exist_ok=True)
        for frame in frames:
            target = mocap / pickle_name(frame, "epic")
            if not target.exists():
                os.link(sources[(frame * 7 + n) % distinct], target)
            n += 1
    return n
