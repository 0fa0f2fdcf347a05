"""Ground truth agrees with the pickles, objects move only during actions, views avoid the robot camera."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from palmcast.data.video import open_reader
from palmcast.hands import frankmocap as fmr
from palmcast.synth.vocabulary import task
from palmcast.world import robot_camera as rc


def _videos(world: dict[str, Path]) -> dict[str, dict]:
    return json.loads((world["truth"] / "videos.json").read_text())


def _meta(world: dict[str, Path], vid: str) -> dict:
    return json.loads((world["truth"] / vid / "video.json").read_text())


def test_pickle_joints_reproject_onto_the_rendered_hand(tiny_world: dict[str, Path]) -> None:
    """FrankMocap's weak-perspective image joints and metric joints land on the true hand."""
    px_err, m_err = [], []
    for vid, v in _videos(tiny_world).items():
        truth = tiny_world["truth"] / vid
        px = np.load(truth / "joints_px.npy")  # (N, 21, 2)
        jc = np.load(truth / "joints_cam.npy")  # (N, 21, 3)
        k = np.load(truth / "K.npy")
        for frame in np.flatnonzero(np.load(truth / "detected.npy")) + 1:
            obs = fmr.load_prediction(
                fmr.pickle_path(tiny_world["hands"], vid, int(frame), v["naming"])
            ).hand(v["hand"])
            assert obs is not None
            px_err.append(np.linalg.norm(obs.joints_img[:, :2] - px[frame - 1], axis=1))
            # metric inverse of the weak-perspective camera (docs/formats.md)
            s, tx, ty = obs.camera
            crop = obs.crop
            z0 = 2 * k[0, 0] / (s * crop)
            c = obs.bbox_top_left + crop / 2
            t = np.array(
                [tx + (c[0] - k[0, 2]) * z0 / k[0, 0], ty + (c[1] - k[1, 2]) * z0 / k[1, 1], z0]
            )
            m_err.append(np.linalg.norm(obs.joints_smpl + t - jc[frame - 1], axis=1))
    px_err, m_err = np.concatenate(px_err), np.concatenate(m_err)
    assert len(px_err) > 21 * 50
    assert np.median(px_err) < 3.0, np.median(px_err)
    assert np.percentile(px_err, 90) < 8.0, np.percentile(px_err, 90)
    assert np.median(m_err) < 0.03, np.median(m_err)


def test_undetected_hands_are_hidden_or_dropped(tiny_world: dict[str, Path]) -> None:
    """Hands out of view are never 'detected'; most visible ones are; some frames have no hand at all."""
    vis_all, det_all = [], []
    for vid in _videos(tiny_world):
        truth = tiny_world["truth"] / vid
        pickled = np.load(truth / "pickled.npy")
        vis, det = np.load(truth / "visible.npy")[pickled], np.load(truth / "detected.npy")[pickled]
        vis_all.append(vis)
        det_all.append(det)
    vis, det = np.concatenate(vis_all), np.concatenate(det_all)
    assert not np.any(det & (vis < 0.5))
    assert det[vis >= 0.5].mean() > 0.85
    full = np.concatenate(
        [np.load(tiny_world["truth"] / v / "visible.npy") for v in _videos(tiny_world)]
    )
    assert (full < 0.5).mean() > 0.05  # idle time with the hand out of view, like a real recording


def test_object_state_changes_during_every_action_and_not_outside(
    tiny_world: dict[str, Path],
) -> None:
    for vid in _videos(tiny_world):
        meta = _meta(tiny_world, vid)
        state = np.load(tiny_world["truth"] / vid / "state.npy")  # (N, D)
        names = meta["state_names"]
        inside = np.zeros(len(state), bool)
        for a in meta["actions"]:
            t = task(a["task"])
            s0, s1 = a["start_frame"] - 1, a["stop_frame"] - 1
            inside[s0 : s1 + 1] = True
            cols = [
                i
                for i, n in enumerate(names)
                if n.startswith(f"{t.kind}/") and (t.part is None or n == f"{t.kind}/{t.part}")
            ]
            if t.part is not None:
                delta = abs(state[s1, cols[0]] - state[s0, cols[0]])
                assert delta > 0.3 * (0.2 if t.kind == "drawers" else 1.0), (vid, a["task"], delta)
                opened = state[s1, cols[0]] > state[s0, cols[0]]
                assert opened == t.opens
            else:
                xyz = [i for i in cols if names[i][-2:] in ("/x", "/y")]
                moved = np.abs(state[s1, xyz] - state[s0, xyz]).reshape(-1, 2)
                per_body = np.linalg.norm(moved, axis=1)
                assert (per_body > 0.03).mean() >= 0.5, (vid, a["task"], per_body)
        outside = np.flatnonzero(~inside)
        runs = np.split(outside, np.flatnonzero(np.diff(outside) > 1) + 1)
        for run in runs:
            if len(run) > 1:
                assert np.allclose(state[run], state[run[0]], atol=1e-9), (vid, run[:3])


def test_hand_free_renders_of_first_and_last_frames(tiny_world: dict[str, Path]) -> None:
    for vid, v in _videos(tiny_world).items():
        meta = _meta(tiny_world, vid)
        path = tiny_world["epic"] / v["participant_id"] / "videos" / f"{vid}.MP4"
        visible = np.load(tiny_world["truth"] / vid / "visible.npy")
        with open_reader(path, "av") as r:
            for a in meta["actions"]:
                for which, frame in (("first", a["start_frame"]), ("last", a["stop_frame"])):
                    free = cv2.imread(
                        str(tiny_world["truth"] / vid / "frames" / f"{a['index']:03d}_{which}.png")
                    )
                    assert free is not None and free.shape == (180, 320, 3)
                    shown = r.read([frame])[0][:, :, ::-1]  # RGB -> BGR
                    diff = np.abs(free.astype(int) - shown.astype(int)).max(axis=2)
                    if visible[frame - 1] > 0.5:
                        assert (diff > 40).mean() > 0.003  # the hand is gone from the re-render
                    assert (diff < 25).mean() > 0.6  # and the rest of the picture is the same


def test_no_view_falls_in_the_robot_camera_range(tiny_world: dict[str, Path]) -> None:
    cameras = set()
    for vid, v in _videos(tiny_world).items():
        cameras.add(v["camera"])
        poses = np.load(tiny_world["truth"] / vid / "cam_to_world.npy")  # (N, 4, 4)
        meta = _meta(tiny_world, vid)
        centres = [np.array(p[:3]) for p in meta["placements"].values()]
        assert len(centres) == 5
        for t in poses[:: max(1, len(poses) // 60)]:
            for c in centres:
                assert not rc.pose_in_range(t[:3, 3] - c, t[:3, 2]), (vid, v["camera"])
        if v["camera"] == "third":
            assert np.allclose(poses, poses[0])  # fixed viewpoint
            assert poses[0][2, 3] - centres[0][2] > rc.HEIGHT_RANGE[1]
    assert cameras == {"ego", "third"}
