"""Record one video: render every frame, write the MP4, the FrankMocap pickles and the ground truth.

Per frame ``k`` (0-based; EPIC frame ``k + 1`` at time ``k / fps``) the
recorder poses the world from the :class:`~palmcast.synth.timeline.Timeline`,
moves the camera, renders RGB (no shadows, no reflections), and measures the
true hand: the 21 OpenPose joints in the world, the OpenCV camera and pixels,
and how much of the hand is visible (joints inside the image and not hidden,
by ``mj_ray`` from the camera centre against everything but the hand). A hand
with under ``min_visible`` of its joints visible is not detected (``{}``),
like a real tracker; a visible one is dropped with probability
``noise.dropout``. Pickles are written for the frames of each labelled segment
plus ``margin`` frames each side. The first and last frame of every action are
re-rendered without the hand (geom group ``HAND_GEOM_GROUP`` hidden).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from palmcast.synth import cameras as cm
from palmcast.synth import frankmocap as fm
from palmcast.synth.errors import SynthError
from palmcast.synth.script import _mat, apply_world_state
from palmcast.synth.timeline import Timeline
from palmcast.world import objects as ob
from palmcast.world.human_hand import FINGER_JOINTS, HAND_GEOM_GROUP, HandPoser, finger_pose_mano
from palmcast.world.kitchen import Kitchen, render_flags

__all__ = [
    "ActionRecord",
    "RecordSettings",
    "VideoRecord",
    "frame_times",
    "record_video",
    "state_names",
]


@dataclass(frozen=True)
class RecordSettings:
    """How a video is recorded."""

    fps: float
    width: int
    height: int
    camera: str  # "ego" or "third"
    naming: str  # FrankMocap frame naming: "video" or "epic"
    margin: int = 2
    min_visible: float = 0.5
    noise: fm.MocapNoise = fm.MocapNoise()
    exclude_robot_range: bool = True  # refuse a frame whose camera falls in the robot camera's range


@dataclass(frozen=True)
class ActionRecord:
    """One labelled action as recorded (frames are EPIC's, 1-based)."""

    index: int
    task: str
    start_time: float
    stop_time: float
    start_frame: int
    stop_frame: int
    manip_start_frame: int
    manip_stop_frame: int
    state_before: dict[str, float]
    state_after: dict[str, float]


@dataclass(frozen=True)
class VideoRecord:
    """What a recorded video holds."""

    frames: int
    duration: float
    actions: list[ActionRecord]
    pickles: int
    detected: int
    thumbnails: dict[int, np.ndarray]  # action index -> small BGR image of its manipulation


def state_names(kit: Kitchen) -> list[str]:
    """Names of the columns of the per-frame object-state array, in order."""
    names: list[str] = []
    for kind, info in kit.objects.items():
        names += [f"{kind}/{role}" for role in info.joint_ranges]
        for body in info.free_bodies:
            names += [f"{kind}/{body}/{c}" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    return names


def _state_vector(kit: Kitchen, data: mujoco.MjData) -> np.ndarray:
    vals: list[float] = []
    for info in kit.objects.values():
        s = ob.read_state(kit.model, data, info)
        vals += [s.joints[r] for r in info.joint_ranges]
        for body in info.free_bodies:
            vals += list(s.poses[body])
    return np.array(vals)


def frame_times(duration: float, fps: float) -> np.ndarray:
    """Times (s) of a video's frames: ``k / fps`` for ``k = 0 .. floor(duration · fps)``."""
    return np.arange(int(np.floor(duration * fps)) + 1) / fps


def _frame_of(t: float, fps: float) -> int:
    """EPIC's rounding of a time to a 1-based frame: max(1, floor(t · fps))."""
    return max(1, int(np.floor(t * fps + 1e-9)))


def record_video(
    kit: Kitchen,
    timeline: Timeline,
    head: cm.EgoHead | cm.ViewHead | cm.ThirdPerson,
    settings: RecordSettings,
    video_id: str,
    participant: str,
    side: str,
    rng: np.random.Generator,
    video_path: Path,
    mocap_dir: Path,
    truth_dir: Path,
    robot_centres: list[np.ndarray],
) -> VideoRecord:
    """Render ``timeline`` into ``video_path`` and write pickles to ``mocap_dir``, truth to ``truth_dir``."""
    model = kit.model
    data = kit.new_data()
    poser = HandPoser(model, kit.hand)
    w, h, fps = settings.width, settings.height, settings.fps
    n = len(frame_times(timeline.duration, fps))
    fovy = head.fovy
    k_mat = cm.intrinsics(w, h, fovy)
    model.cam_fovy[kit.camera_id] = fovy
    front_y, counter_h = -kit.layout.counter_half[1], kit.layout.counter_height
    actions: list[ActionRecord] = []
    pickle_frames: set[int] = set()
    for i, a in enumerate(timeline.actions):
        sf, ef = _frame_of(a.t0, fps), min(_frame_of(a.t1, fps), n)
        actions.append(
            ActionRecord(
                i, a.task.id, a.t0, a.t1, sf, ef, _frame_of(a.manip[0], fps), _frame_of(a.manip[1], fps) + 1,
                a.state_before, a.state_after,
            )
        )  # fmt: skip
        pickle_frames.update(range(max(1, sf - settings.margin), min(n, ef + settings.margin) + 1))
    first_last = {a.start_frame: a.index for a in actions} | {
        a.stop_frame: a.index for a in actions
    }
    thumb_frames = {(a.manip_start_frame + a.manip_stop_frame) // 2: a.index for a in actions}
    video_path.parent.mkdir(parents=True, exist_ok=True)
    mocap_dir.mkdir(parents=True, exist_ok=True)
    (truth_dir / "frames").mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not writer.isOpened():
        raise SynthError(f"record.py: cannot open a video writer for {video_path} (cv2 mp4v)")
    renderer = mujoco.Renderer(model, h, w)
    opt = mujoco.MjvOption()
    hidden = mujoco.MjvOption()
    hidden.geomgroup[HAND_GEOM_GROUP] = 0
    ray_groups = np.array([1, 1, 0, 1, 0, 0], np.uint8)
    hand_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, kit.hand.root_body)
    betas = rng.normal(0, 0.5, 10)
    names = state_names(kit)
    arrays: dict[str, list[Any]] = {
        k: []
        for k in ("joints_world", "joints_cam", "joints_px", "palm_world", "palm_rot_world", "palm_cam", "palm_rot_cam",
                  "cam_to_world", "visible", "detected", "pickled", "action", "state")
    }  # fmt: skip
    thumbs: dict[int, np.ndarray] = {}
    detected_count = 0
    third_pose = head.pose() if isinstance(head, cm.ThirdPerson) else None
    geomid = np.zeros(1, np.int32)
    for k in range(n):
        frame = k + 1
        t = k / fps
        fs = timeline.at(t)
        poser.set_pose(
            data, fs.palm_pos, _mat(fs.palm_quat), dict(zip(FINGER_JOINTS, fs.fingers, strict=True))
        )
        apply_world_state(kit, data, fs.state)
        if third_pose is not None:
            pose = third_pose
        elif isinstance(head, cm.ViewHead):
            pose = head.pose(t, fs.focus, fs.slot, counter_h)
        else:
            pose = head.pose(t, fs.focus, front_y, counter_h)
        if settings.exclude_robot_range and cm.in_robot_range(pose, robot_centres):
            raise SynthError(
                f"record.py: {video_id} frame {frame}: camera falls in the robot camera's pose range"
            )
        model.cam_pos[kit.camera_id] = pose.position
        model.cam_quat[kit.camera_id] = cm.mujoco_quat(pose)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        renderer.update_scene(data, kit.camera_id, scene_option=opt)
        render_flags(renderer.scene)
        bgr = np.ascontiguousarray(renderer.render()[:, :, ::-1])
        writer.write(bgr)
        jw = poser.joints21(data)  # (21, 3) world
        jc = pose.world_to_camera(jw)  # (21, 3) OpenCV camera
        px = np.full((21, 2), np.nan)
        front = jc[:, 2] > 0.02
        px[front] = jc[front, :2] / jc[front, 2:3] * k_mat[[0, 1], [0, 1]] + k_mat[:2, 2]
        inside = (
            front & (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
        )
        seen = np.zeros(21, bool)
        for j in np.flatnonzero(inside):
            vec = jw[j] - pose.position
            dist = float(np.linalg.norm(vec))
            hit = mujoco.mj_ray(
                model, data, pose.position, vec / dist, ray_groups, 1, hand_body, geomid
            )
            seen[j] = hit < 0 or hit > dist - 0.012
        visible = float(seen.mean())
        pc, rw = poser.palm_frame(data)
        rc = pose.rotation.T @ rw  # canonical hand rotation in the OpenCV camera
        pickled = frame in pickle_frames
        detected = False
        if pickled:
            hand = bbox = None
            if visible >= settings.min_visible and rng.random() >= settings.noise.dropout:
                hand, bbox = fm.hand_prediction(
                    jc, rc, k_mat, bgr, finger_pose_mano(dict(zip(FINGER_JOINTS, fs.fingers, strict=True)), side),
                    betas, settings.noise, rng,
                )  # fmt: skip
                detected = True
                detected_count += 1
            image = fm.image_name(frame, settings.naming)
            image_path = (
                f"frames/{video_id}/{image}"
                if settings.naming == "video"
                else f"{participant}/rgb_frames/{video_id}/{image}"
            )
            fm.write_pickle(
                mocap_dir / fm.pickle_name(frame, settings.naming),
                fm.prediction_dict(image_path, side, hand, bbox),
            )
        if frame in first_last:
            renderer.update_scene(data, kit.camera_id, scene_option=hidden)
            render_flags(renderer.scene)
            free = np.ascontiguousarray(renderer.render()[:, :, ::-1])
            idx = first_last[frame]
            for a in actions:
                if a.index == idx:
                    if a.start_frame == frame:
                        cv2.imwrite(str(truth_dir / "frames" / f"{a.index:03d}_first.png"), free)
                    if a.stop_frame == frame:
                        cv2.imwrite(str(truth_dir / "frames" / f"{a.index:03d}_last.png"), free)
        if frame in thumb_frames:
            thumbs[thumb_frames[frame]] = cv2.resize(
                bgr, (w // 2, h // 2), interpolation=cv2.INTER_AREA
            )
        arrays["joints_world"].append(jw)
        arrays["joints_cam"].append(jc)
        arrays["joints_px"].append(px)
        arrays["palm_world"].append(pc)
        arrays["palm_rot_world"].append(rw)
        arrays["palm_cam"].append(pose.world_to_camera(pc))
        arrays["palm_rot_cam"].append(rc)
        arrays["cam_to_world"].append(pose.matrix())
        arrays["visible"].append(visible)
        arrays["detected"].append(detected)
        arrays["pickled"].append(pickled)
        arrays["action"].append(fs.action)
        arrays["state"].append(_state_vector(kit, data))
    writer.release()
    renderer.close()
    for key, vals in arrays.items():
        arr = np.asarray(vals)
        if arr.dtype == np.float64 and key not in ("cam_to_world",):
            arr = arr.astype(np.float64)
        np.save(truth_dir / f"{key}.npy", arr, allow_pickle=False)
    np.save(truth_dir / "K.npy", k_mat, allow_pickle=False)
    meta = {
        "video_id": video_id,
        "frames": n,
        "fps": fps,
        "width": w,
        "height": h,
        "fovy": fovy,
        "camera": settings.camera,
        "hand": side,
        "naming": settings.naming,
        "state_names": names,
        "placements": {k: [p.x, p.y, p.z, p.yaw] for k, p in kit.layout.placements.items()},
        "counter_height": kit.layout.counter_height,
        "actions": [a.__dict__ for a in actions],
    }
    (truth_dir / "video.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return VideoRecord(n, n / fps, actions, len(pickle_frames), detected_count, thumbs)
