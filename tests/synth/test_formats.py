"""The tiny world's files read as EPIC-KITCHENS-100 and FrankMocap outputs, with the project's own readers."""

from __future__ import annotations

import csv
import json
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

from palmcast.data import epic as epic_reader
from palmcast.data.video import open_reader
from palmcast.hands import frankmocap as fmr
from palmcast.synth import epic as epic_writer
from palmcast.synth import frankmocap as fmw
from palmcast.synth.vocabulary import TASK_IDS, TASKS

# upstream's save_pred_to_pkl (mocap_utils/demo_utils.py) and HandMocap.regress key orders
UPSTREAM_KEYS = ["demo_type", "smpl_type", "image_path", "body_bbox_list", "hand_bbox_list", "save_mesh",
                 "pred_output_list"]
UPSTREAM_HAND_KEYS = ["pred_joints_smpl", "faces", "bbox_scale_ratio", "bbox_top_left", "pred_camera",
                      "img_cropped", "pred_hand_pose", "pred_hand_betas", "pred_joints_img"]


def _videos(world: dict[str, Path]) -> dict[str, dict]:
    return json.loads((world["truth"] / "videos.json").read_text())


def test_csvs_have_exact_columns_and_parse(tiny_world: dict[str, Path]) -> None:
    ann = tiny_world["annotations"]
    for name in ("EPIC_100_train.csv", "EPIC_100_validation.csv"):
        with open(ann / name, newline="") as f:
            header = next(csv.reader(f))
        assert tuple(header) == epic_writer.FULL_COLUMNS == epic_reader.FULL_COLUMNS
    with open(ann / "EPIC_100_video_info.csv", newline="") as f:
        assert tuple(next(csv.reader(f))) == epic_reader.VIDEO_INFO_COLUMNS
    segs = epic_reader.read_annotations(ann, ["train", "validation"])
    info = epic_reader.read_video_info(ann / "EPIC_100_video_info.csv")
    assert len({s.narration_id for s in segs}) == len(segs)
    by_id = {t.narration: t for t in TASKS}
    for s in segs:
        fps = info[s.video_id].fps
        # frame numbers follow the timestamps: max(1, floor(t · fps)) (timestamps carry 2 decimals)
        assert abs(s.start_frame - epic_reader.time_to_frame(s.start_timestamp, fps)) <= 1
        assert abs(s.stop_frame - epic_reader.time_to_frame(s.stop_timestamp, fps)) <= 1
        assert s.start_frame < s.stop_frame
        assert s.stop_timestamp - s.start_timestamp >= 2.0  # a 2 s clip fits every action
        t = by_id[s.narration]
        assert (s.verb, s.verb_class, s.noun, s.noun_class) == (
            t.verb,
            t.verb_class,
            t.noun,
            t.noun_class,
        )
        assert s.all_nouns == t.all_nouns and s.all_noun_classes == t.all_noun_classes
        assert s.narration_id.startswith(s.video_id + "_") and s.video_id.startswith(
            s.participant_id + "_"
        )
    assert {info[v].width for v in info} == {320, 240} and {info[v].height for v in info} == {180}
    videos = json.loads((tiny_world["truth"] / "videos.json").read_text())
    assert all((info[v].width, info[v].height) == (videos[v]["width"], videos[v]["height"]) for v in info)
    assert {info[v].fps for v in info} == {10.0, 12.5}


def test_split_by_video_and_every_task_present(tiny_world: dict[str, Path]) -> None:
    ann = tiny_world["annotations"]
    train = epic_reader.read_split(ann / "EPIC_100_train.csv", "train")
    val = epic_reader.read_split(ann / "EPIC_100_validation.csv", "validation")
    assert train and val
    assert not {s.video_id for s in train} & {s.video_id for s in val}
    actions = json.loads((tiny_world["truth"] / "actions.json").read_text())
    counts = {t: 0 for t in TASK_IDS}
    for a in actions.values():
        counts[a["task"]] += 1
    assert min(counts.values()) >= 1
    assert set(actions) == {s.narration_id for s in train + val}


def test_videos_decode_with_the_project_reader(tiny_world: dict[str, Path]) -> None:
    for vid, v in _videos(tiny_world).items():
        path = tiny_world["epic"] / v["participant_id"] / "videos" / f"{vid}.MP4"
        with open_reader(path, "av") as r:
            assert r.num_frames == v["frames"]
            first, last = r.read([1, v["frames"]])
        assert first.shape == (v["height"], v["width"], 3) and first.dtype == np.uint8
        assert first.std() > 5 and last.std() > 5  # a real picture, not a blank frame


def test_every_pickle_loads_restricted_and_matches_the_schema(tiny_world: dict[str, Path]) -> None:
    videos = _videos(tiny_world)
    namings = set()
    for vid, v in videos.items():
        mocap = tiny_world["hands"] / vid / "mocap"
        naming = fmr.detect_naming(mocap)
        assert naming == v["naming"]
        namings.add(naming)
        pickled = np.load(tiny_world["truth"] / vid / "pickled.npy")
        detected = np.load(tiny_world["truth"] / vid / "detected.npy")
        files = sorted(mocap.iterdir())
        assert len(files) == int(pickled.sum())
        for frame in np.flatnonzero(pickled) + 1:
            path = fmr.pickle_path(tiny_world["hands"], vid, int(frame), naming)
            raw = fmr.safe_load(path)
            # upstream's save_pred_to_pkl: an OrderedDict top level in its key order
            assert type(raw) is OrderedDict and list(raw) == UPSTREAM_KEYS
            assert b"OrderedDict" in path.read_bytes()
            assert (
                raw["demo_type"] == "hand"
                and raw["smpl_type"] == "smplx"
                and raw["body_bbox_list"] == [None]
            )
            other = "left_hand" if v["hand"] == "right" else "right_hand"
            assert (
                raw["pred_output_list"][0][other] == {} and raw["hand_bbox_list"][0][other] is None
            )
            hands = fmr.parse_prediction(raw, str(path))
            obs = hands.hand(v["hand"])
            assert (obs is not None) == bool(detected[frame - 1])
            if obs is None:
                assert raw["pred_output_list"][0][f"{v['hand']}_hand"] == {}
                continue
            h = raw["pred_output_list"][0][f"{v['hand']}_hand"]
            for key, shape, dtype in [
                ("pred_camera", (3,), np.float32), ("pred_joints_smpl", (21, 3), np.float32),
                ("pred_joints_img", (21, 3), np.float32), ("pred_hand_pose", (1, 48), np.float32),
                ("pred_hand_betas", (1, 10), np.float32), ("bbox_top_left", (2,), np.int32),
                ("img_cropped", (224, 224, 3), np.uint8),
            ]:  # fmt: skip
                assert h[key].shape == shape and h[key].dtype == dtype, key
            assert list(h) == UPSTREAM_HAND_KEYS  # no vertices without --save_mesh
            assert np.allclose(h["pred_joints_smpl"][5], 0.0, atol=1e-6)  # origin at joint 5
            assert h["faces"].ndim == 2 and h["faces"].shape[1] == 3
            # upstream: ratio = 224 / new_size with an integer crop side, a numpy float64 scalar
            assert type(h["bbox_scale_ratio"]) is np.float64
            crop = 224.0 / h["bbox_scale_ratio"]
            assert abs(crop - round(crop)) < 1e-6 and (h["bbox_top_left"] >= 0).all()
            box = raw["hand_bbox_list"][0][f"{v['hand']}_hand"]
            assert box.shape == (4,) and box.dtype == np.float32
    assert namings == {"video", "epic"}  # readers must handle both


def test_pickle_names_agree_with_the_reader() -> None:
    for naming in fmr.NAMINGS:
        for frame in (1, 2, 57, 12345):
            assert fmw.pickle_name(frame, naming) == fmr.pickle_name(frame, naming)


def test_contact_sheets_for_every_task(tiny_world: dict[str, Path]) -> None:
    import cv2

    for t in TASK_IDS:
        img = cv2.imread(str(tiny_world["sheets"] / f"{t}.png"))
        assert img is not None and img.shape[0] > 50, t


@pytest.mark.parametrize(
    "seconds,text2,text3",
    [(0.0, "00:00:00.00", "00:00:00.000"), (3661.257, "01:01:01.26", "01:01:01.257")],
)
def test_timestamp_format(seconds: float, text2: str, text3: str) -> None:
    assert epic_writer.format_timestamp(seconds, 2) == text2
    assert epic_writer.format_timestamp(seconds, 3) == text3
    assert epic_reader.parse_timestamp(text3) == pytest.approx(seconds, abs=1e-3)
