"""Label clips with palm trajectories h_1..h_T from FrankMocap outputs.

For each clip (a row of the clip stage's ``index.csv``) the pickles of its T
frames are loaded safely, the chosen hand's palm pose is computed in the first
frame's image/camera (:mod:`palmcast.hands.palm_pose`, optionally through the
ego-motion homographies of :mod:`palmcast.data.egomotion`) and the track is
gap-filled and checked (:mod:`palmcast.hands.trajectories`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from palmcast.config import check_keys
from palmcast.data.clips import read_table
from palmcast.data.egomotion import (
    EgoMotionConfig,
    chain_to_first,
    hand_mask,
    rotation_from_homography,
    scale_homography,
)
from palmcast.errors import PalmcastError
from palmcast.hands.frankmocap import (
    FrameHands,
    FrankMocapError,
    HandObservation,
    UnsafePickleError,
    detect_naming,
    load_prediction,
    mocap_dir,
    pickle_path,
)
from palmcast.hands.palm_pose import mirror_pose, palm_pose
from palmcast.hands.trajectories import Track, TrajectoryConfig, build_track, interpolate_poses

HAND_CHOICES = ("right", "left", "auto")
EGOMOTION_FAILURES = ("reject", "still")  # a failed homography rejects the clip, or the camera is taken as still
REQUIRED_INDEX_COLUMNS = ("clip_id", "video_id", "frame_numbers", "frames", "width", "height")


class LabelError(PalmcastError, ValueError):
    """Bad label parameters or an unreadable clip index."""


@dataclass(frozen=True)
class LabelConfig:
    """Parameters of the labels stage (``LabelConfig.from_params`` validates a params dict)."""

    hand: str = "right"  # right | left | auto (the hand detected in more of the clip's frames)
    # Left-hand tracks are kept only mirrored into the right-hand frame, and the features stage
    # then mirrors those clips' frames too (clips.csv's ``mirrored``): image and labels together.
    mirror_left: bool = False
    egomotion: bool = False  # map later frames into frame 1 with chained homographies
    egomotion_failure: str = "reject"  # a pair without a homography: reject the clip | still (H = I across it)
    focal_px: float | None = None  # focal length (native pixels) to also compensate camera rotation
    image_size: tuple[int, int] | None = None  # (W, H) of the images FrankMocap saw; None: the clip's native size
    search_frames: int = 1  # a sampled frame without a detection takes it from video frames up to this far away
    max_gap: int = 2
    max_missing: int = 3
    max_end_gap: int = 1
    max_step_xy: float = 0.35
    max_step_log_scale: float = 1.0
    max_step_deg: float = 120.0

    def __post_init__(self) -> None:
        if self.hand not in HAND_CHOICES:
            raise LabelError(f"labels param hand={self.hand!r}; valid: {list(HAND_CHOICES)}")
        if self.egomotion_failure not in EGOMOTION_FAILURES:
            raise LabelError(f"labels param egomotion_failure={self.egomotion_failure!r}; valid: {list(EGOMOTION_FAILURES)}")
        if self.hand != "right" and not self.mirror_left:
            raise LabelError(f"labels param hand={self.hand!r} needs mirror_left: true (left-hand labels are "
                             "kept only mirrored, with their frames mirrored too); or use hand: right")
        if self.focal_px is not None and not (math.isfinite(self.focal_px) and self.focal_px > 0):
            raise LabelError(f"labels param focal_px={self.focal_px!r} must be null or a positive number")
        if isinstance(self.search_frames, bool) or not isinstance(self.search_frames, int) or self.search_frames < 0:
            raise LabelError(f"labels param search_frames={self.search_frames!r} must be an integer >= 0")
        if self.image_size is not None and (len(self.image_size) != 2 or min(self.image_size) < 1):
            raise LabelError(f"labels param image_size={self.image_size!r} must be null or [W, H]")
        self.trajectory()  # validates the gap/jump bounds

    def trajectory(self) -> TrajectoryConfig:
        return TrajectoryConfig(self.max_gap, self.max_missing, self.max_end_gap, self.max_step_xy,
                                self.max_step_log_scale, self.max_step_deg)

    @classmethod
    def from_params(cls, params: dict) -> LabelConfig:
        params = {k: v for k, v in params.items() if k != "shards"}  # the engine's shard count
        check_keys(cls, params, LabelError, "labels params")
        p = dict(params)
        if p.get("image_size") is not None:
            p["image_size"] = tuple(int(v) for v in p["image_size"])
        return cls(**p)


@dataclass(frozen=True)
class ClipLabel:
    """One clip's result: a track (or rejection) and which hand/naming were used."""

    clip_id: str
    video_id: str
    track: Track | None
    hand: str
    naming: str | None
    reason: str | None = None
    detail: str = ""
    missing_pickles: int = 0
    from_neighbours: int = 0
    missing_names: tuple[str, ...] = ()  # the sampled frames' pickles that are not there (file names)
    # (T, 2, 8): each frame's right and left hand box, wrist and knuckle (see hand_boxes); NaN: not detected
    boxes: np.ndarray | None = None
    still_pairs: int = 0  # frame pairs without a homography, taken as a still camera
    joints: np.ndarray | None = None  # (T, 2, 21, 2): each hand's 21 joints (see hand_joints); NaN: not detected


@dataclass
class LabelSet:
    """All kept trajectories and the rejections."""

    rows: list[dict[str, str]] = field(default_factory=list)
    trajectories: list[np.ndarray] = field(default_factory=list)  # each (T, 8)
    detected: list[np.ndarray] = field(default_factory=list)  # each (T,)
    boxes: list[np.ndarray] = field(default_factory=list)  # each (T, 2, 8), see hand_boxes
    joints: list[np.ndarray] = field(default_factory=list)  # each (T, 2, 21, 2), see hand_joints
    rejections: list[ClipLabel] = field(default_factory=list)
    naming: dict[str, str | None] = field(default_factory=dict)  # video_id -> naming
    missing_pickles: int = 0
    missing_by_video: dict[str, list[str]] = field(default_factory=dict)  # video -> missing sampled pickles
    sampled_by_video: dict[str, int] = field(default_factory=dict)  # video -> sampled frames asked for
    from_neighbours: int = 0
    frames: int = 0
    still_pairs: int = 0
    still_clips: int = 0


def read_index(path: Path) -> list[dict[str, str]]:
    """The clip stage's ``index.csv`` rows, checked for the columns labels needs."""
    rows = read_table(path, REQUIRED_INDEX_COLUMNS, LabelError)
    for i, r in enumerate(rows, start=2):
        try:
            [int(n) for n in r["frame_numbers"].split(";")]
            int(r["width"]), int(r["height"])
        except ValueError:
            raise LabelError(f"{path}:{i}: frame_numbers/width/height are not integers") from None
    return rows


def _choose(frames: list[FrameHands], which: str) -> str:
    if which != "auto":
        return which
    right = sum(f.right is not None for f in frames)
    left = sum(f.left is not None for f in frames)
    return "left" if left > right else "right"


def _egomotion(row: dict[str, str], clips_dir: Path, frames: list[FrameHands], size: tuple[int, int],
               cfg: LabelConfig, causes: dict[int, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Homographies (T, 3, 3) into frame 1 at label resolution, success mask, optional rotations."""
    images = []
    for rel in row["frames"].split(";"):
        img = cv2.imread(str(clips_dir / rel), cv2.IMREAD_COLOR)
        if img is None:
            raise LabelError(f"{clips_dir / rel}: clip frame cannot be read")
        images.append(img[..., ::-1])
    ih, iw = images[0].shape[:2]
    sx, sy = iw / size[0], ih / size[1]
    masks = []
    for f in frames:
        boxes = []
        for obs in (f.right, f.left):
            if obs is not None:
                boxes.append(np.array([obs.bbox_top_left[0] * sx, obs.bbox_top_left[1] * sy, obs.crop * sx, obs.crop * sy]))
        masks.append(hand_mask((ih, iw), boxes))
    hs, ok = chain_to_first(images, EgoMotionConfig(), masks, cfg.egomotion_failure == "still", causes)
    hs = np.stack([scale_homography(h, sx, sy) for h in hs])  # (T, 3, 3) at label resolution
    rots = None
    if cfg.focal_px is not None:
        fx = cfg.focal_px * size[0] / int(row["width"])
        k = np.array([[fx, 0, (size[0] - 1) / 2], [0, fx, (size[1] - 1) / 2], [0, 0, 1]])
        rots = np.stack([rotation_from_homography(h, k) for h in hs])
    return hs, ok, rots


def _neighbour(hands_root: Path, vid: str, frame: int, naming: str, hand: str, step: int, reach: int,
               ) -> tuple[int, HandObservation] | None:
    """The nearest detection of ``hand`` in video frames frame+step, frame+2·step, ... (up to ``reach``)."""
    for d in range(1, reach + 1):
        path = pickle_path(hands_root, vid, frame + step * d, naming)
        if frame + step * d < 1 or not path.is_file():
            continue
        try:
            obs = load_prediction(path).hand(hand)
        except UnsafePickleError:
            raise
        except FrankMocapError:
            continue  # a bad neighbour only means no help from it
        if obs is not None:
            return d, obs
    return None


def label_clip(row: dict[str, str], hands_root: Path, clips_dir: Path, naming: str | None,
               cfg: LabelConfig) -> ClipLabel:
    """Trajectory (or rejection) of one clip. Unsafe pickles raise; corrupt ones reject the clip."""
    cid, vid = row["clip_id"], row["video_id"]
    if naming is None:
        return ClipLabel(cid, vid, None, cfg.hand, None, "no_hand_outputs",
                         f"{mocap_dir(hands_root, vid)}: no *_prediction_result.pkl files")
    numbers = [int(n) for n in row["frame_numbers"].split(";")]
    frames: list[FrameHands] = []
    missing = 0
    absent: list[str] = []
    for n in numbers:
        path = pickle_path(hands_root, vid, n, naming)
        if not path.is_file():
            missing += 1
            absent.append(path.name)
            frames.append(FrameHands(None, None))
            continue
        try:
            frames.append(load_prediction(path))
        except UnsafePickleError:
            raise
        except FrankMocapError as e:
            return ClipLabel(cid, vid, None, cfg.hand, naming, "bad_pickle", str(e), missing)
    hand = _choose(frames, cfg.hand)
    size = cfg.image_size or (int(row["width"]), int(row["height"]))
    hs: np.ndarray | None = None
    rots = None
    causes: dict[int, str] = {}
    if cfg.egomotion:
        hs, ok, rots = _egomotion(row, clips_dir, frames, size, cfg, causes)
        if causes and cfg.egomotion_failure == "reject":
            t = min(causes)
            return ClipLabel(cid, vid, None, hand, naming, "egomotion_failed",
                             f"no homography between frames {numbers[t - 1]} and {numbers[t]}: {causes[t]}", missing)
    poses = np.zeros((len(numbers), 8))
    detected = np.zeros(len(numbers), dtype=bool)
    known = np.zeros(len(numbers), dtype=bool)  # detected, or filled from neighbouring video frames
    for t, f in enumerate(frames):
        h_t = None if hs is None else hs[t]
        r_t = None if rots is None else rots[t]

        def pose(o: HandObservation) -> np.ndarray:
            return palm_pose(o, size[0], size[1], h_t, r_t)  # noqa: B023 - used in this iteration only

        obs = f.hand(hand)
        if obs is not None:
            poses[t], detected[t], known[t] = pose(obs), True, True
            continue
        before = _neighbour(hands_root, vid, numbers[t], naming, hand, -1, cfg.search_frames)
        after = _neighbour(hands_root, vid, numbers[t], naming, hand, +1, cfg.search_frames)
        if before and after:  # interpolate in time between the two nearest detections
            lam = np.array([before[0] / (before[0] + after[0])])
            poses[t] = interpolate_poses(pose(before[1]), pose(after[1]), lam)[0]
        elif before or after:
            poses[t] = pose((before or after)[1])  # type: ignore[index]
        else:
            continue
        known[t] = True
    boxes, joints = hand_boxes(frames, size), hand_joints(frames, size)
    if hand == "left":  # LabelConfig allows a left hand only with mirror_left
        poses[known] = mirror_pose(poses[known])
        boxes = mirror_boxes(boxes)
        joints = np.stack([1.0 - joints[..., 0], joints[..., 1]], -1)
    track = build_track(poses, known, cfg.trajectory())
    track = replace(track, detected=detected)
    detail = track.detail
    if track.reason is not None and absent:  # say what is missing, not only what the gaps then caused
        detail += (f"; {len(absent)} of {len(numbers)} sampled frames have no pickle in {mocap_dir(hands_root, vid)} "
                   f"({', '.join(absent[:3])}{', ...' if len(absent) > 3 else ''})")
    return ClipLabel(cid, vid, track, hand, naming, track.reason, detail, missing,
                     int((known & ~detected).sum()), tuple(absent), boxes, len(causes), joints)


def mirror_boxes(boxes: np.ndarray) -> np.ndarray:
    """:func:`hand_boxes` (..., 8) of a horizontally mirrored image (slots keep FrankMocap's right/left)."""
    out = np.array(boxes, dtype=np.float64, copy=True)
    out[..., 0] = 1.0 - boxes[..., 0] - boxes[..., 2]
    out[..., 4] = 1.0 - boxes[..., 4]
    out[..., 6] = 1.0 - boxes[..., 6]
    return out


def hand_boxes(frames: list[FrameHands], size: tuple[int, int]) -> np.ndarray:
    """(T, 2, 8) per frame, right then left hand: the crop box [x, y, w, h], the wrist [x, y] and the
    middle-finger knuckle [x, y], normalised by the image size (NaN where not detected). What the
    features stage inpaints (the hand and, along knuckle -> wrist, the forearm) so that the model
    cannot find the start by finding the hand."""
    out = np.full((len(frames), 2, 8), np.nan)
    norm = np.array([size[0], size[1]], float)
    for t, f in enumerate(frames):
        for k, obs in enumerate((f.right, f.left)):
            if obs is not None:
                out[t, k, :2] = obs.bbox_top_left / norm
                out[t, k, 2:4] = obs.crop / norm
                out[t, k, 4:6] = obs.joints_img[0, :2] / norm  # OpenPose joint 0: the wrist
                out[t, k, 6:8] = obs.joints_img[9, :2] / norm  # joint 9: the middle finger's knuckle
    return out


def hand_joints(frames: list[FrameHands], size: tuple[int, int]) -> np.ndarray:
    """(T, 2, 21, 2) per frame, right then left hand: FrankMocap's 21 joints in the image
    (``pred_joints_img``), normalised by the image size (NaN where not detected). The features
    stage masks the hand tightly around them instead of its padded crop box."""
    out = np.full((len(frames), 2, 21, 2), np.nan)
    norm = np.array([size[0], size[1]], float)
    for t, f in enumerate(frames):
        for k, obs in enumerate((f.right, f.left)):
            if obs is not None:
                out[t, k] = obs.joints_img[:, :2] / norm
    return out


def label_clips(rows: list[dict[str, str]], hands_root: Path, clips_dir: Path, cfg: LabelConfig,
                progress: Callable[[Iterable, int, str], Iterable] | None = None) -> LabelSet:
    """Label every clip in index order; the kept rows keep their order."""
    out = LabelSet()
    it = progress(rows, len(rows), "labels") if progress else rows
    for row in it:
        vid = row["video_id"]
        if vid not in out.naming:
            out.naming[vid] = detect_naming(mocap_dir(hands_root, vid))
        lab = label_clip(row, hands_root, clips_dir, out.naming[vid], cfg)
        out.missing_pickles += lab.missing_pickles
        out.sampled_by_video[vid] = out.sampled_by_video.get(vid, 0) + len(row["frame_numbers"].split(";"))
        if lab.missing_names:
            out.missing_by_video.setdefault(vid, []).extend(lab.missing_names)
        out.from_neighbours += lab.from_neighbours
        out.still_pairs += lab.still_pairs
        out.still_clips += lab.still_pairs > 0
        out.frames += len(row["frame_numbers"].split(";"))
        if lab.reason is not None or lab.track is None or lab.track.poses is None:
            out.rejections.append(lab)
            continue
        size = cfg.image_size or (int(row["width"]), int(row["height"]))
        out.rows.append(row | {"width": str(size[0]), "height": str(size[1]),
                               "mirrored": "1" if lab.hand == "left" else "0", "hand": lab.hand,
                               "naming": lab.naming or ""})
        out.trajectories.append(lab.track.poses)
        out.detected.append(lab.track.detected)
        out.boxes.append(lab.boxes)
        out.joints.append(lab.joints)
    return out


def missing_by_video(labels: LabelSet) -> dict[str, dict]:
    """``{video: {"missing": n, "sampled": m, "first": [file names]}}`` of the sampled frames without a
    pickle (a FrankMocap run that stopped part-way, or was run on other frames)."""
    out = {}
    for vid, names in sorted(labels.missing_by_video.items()):
        unique = sorted(set(names))
        out[vid] = {"missing": len(unique), "sampled": labels.sampled_by_video.get(vid, 0), "first": unique[:5]}
    return out


def missing_line(labels: LabelSet) -> str:
    """One line naming the videos whose sampled frames lack pickles, or ''."""
    per = missing_by_video(labels)
    if not per:
        return ""
    shown = "; ".join(f"{v}: {e['missing']} of {e['sampled']} (e.g. {e['first'][0]})" for v, e in list(per.items())[:4])
    more = f"; +{len(per) - 4} more videos" if len(per) > 4 else ""
    return f"sampled frames without a FrankMocap pickle: {shown}{more} (quality.json -> missing_pickles_by_video)"


def quality(labels: LabelSet, n_in: int) -> dict:
    """Label-quality summary: counts, rejections by reason, namings, detection rates."""
    det = np.array(labels.detected) if labels.detected else np.zeros((0, 0), bool)
    return {
        "clips_in": n_in,
        "clips_kept": len(labels.rows),
        "rejections": dict(sorted(Counter(r.reason for r in labels.rejections).items())),
        "naming": dict(sorted(Counter(v or "none" for v in labels.naming.values()).items())),
        "hands": dict(sorted(Counter(r["hand"] for r in labels.rows).items())),
        "frames_detected_fraction": float(det.mean()) if det.size else 0.0,
        "frames_interpolated": int((~det).sum()) if det.size else 0,
        "missing_pickles": labels.missing_pickles,
        "missing_pickles_by_video": missing_by_video(labels),
        "frames_from_neighbours": labels.from_neighbours,
        "egomotion_failures": {"clips_rejected": sum(r.reason == "egomotion_failed" for r in labels.rejections),
                               "clips_treated_still": labels.still_clips, "pairs_treated_still": labels.still_pairs},
    }
