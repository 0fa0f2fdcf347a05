"""Rerun recordings (``.rrd``) of trials: the robot, its camera and the object over the whole trial.

A recording is made by replaying a trial (`record_trial`): the same scene, seed
and policy as in the trials stage, with a `TrialRecorder` called after every
control step. The recorder only reads the simulation (poses, joints, renders),
so the replayed result equals the trial's row in ``trials.csv`` — the
recordings stage checks that — and recording is a side output that never
touches a trial's result or its key.

What a recording holds (world = the robot's base frame, metres):

- ``/world/robot/<link>`` and ``/world/scene/<body>``: every visible geom of the
  MuJoCo model (its meshes, boxes, spheres, capsules, cylinders) once, in its
  body's frame, and the body's pose at every step (timelines ``step`` and
  ``sim_time``);
- ``/robot/joints/<joint>``: the 7 arm joints and 2 fingers, per step;
- ``/world/camera``: the true camera pose and pinhole; ``/world/camera/image/rgb``
  and ``/depth`` every ``camera_every`` steps; the predicted pixel path and the
  executed TCP path projected into the image (``predicted``, ``executed``);
- ``/world/paths/predicted`` (the TCP targets) and ``/world/paths/executed`` in 3D,
  ``/world/tcp`` per step;
- ``/object/state/<scalar>`` per step; ``/object/initial/…`` and ``/object/final/…``;
- ``/camera/initial`` (with ``/predicted``) and ``/camera/goal``: what the policy saw;
- a blueprint: the 3D scene beside the camera view, joint and object plots below.

Recordings are for looking at trials (``rerun FILE.rrd``); rerun stamps them with
wall-clock times, so they are not byte-stable.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from palmcast.trials.runner import TrialRecord
from palmcast.world.robot import ARM_JOINTS, FINGER_JOINTS, RobotScene
from palmcast.world.success import state_scalars

VISIBLE_GROUPS = (0, 1, 2)  # MuJoCo's viewer shows these groups by default; 3+ are collision shapes
PREDICTED = (230, 40, 40)
EXECUTED = (40, 200, 40)


def _rgba(model: mujoco.MjModel, g: int) -> list[int]:
    mat = int(model.geom_matid[g])
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return [int(round(255 * float(c))) for c in rgba]


def _geom_archetype(rr: Any, model: mujoco.MjModel, g: int) -> Any | None:
    """The rerun archetype of geom ``g`` in its own frame (None for planes and unknown types)."""
    t, size, colour = int(model.geom_type[g]), model.geom_size[g], _rgba(model, g)
    gt = mujoco.mjtGeom
    if t == gt.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return rr.Mesh3D(vertex_positions=model.mesh_vert[v0:v0 + nv], triangle_indices=model.mesh_face[f0:f0 + nf],
                         albedo_factor=colour)
    if t == gt.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[colour], fill_mode="solid")
    if t == gt.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[colour], fill_mode="solid")
    if t == gt.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[colour], fill_mode="solid")
    if t == gt.mjGEOM_CAPSULE:  # rerun's capsule runs from its origin along +z
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[colour])
    if t == gt.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[colour], fill_mode="solid")
    return None


def _xyzw(wxyz: np.ndarray) -> list[float]:
    return [float(wxyz[1]), float(wxyz[2]), float(wxyz[3]), float(wxyz[0])]


def body_paths(scene: RobotScene) -> dict[int, str]:
    """Entity path of every body: ``/world/robot/<link>`` for the Panda, ``/world/scene/<name>`` else."""
    robot = {int(b) for b in scene.robot_body_ids}
    out = {}
    for b in range(scene.model.nbody):
        name = scene.model.body(b).name.replace("/", "_") or f"body{b}"
        out[b] = f"/world/robot/{name}" if b in robot else f"/world/scene/{name}"
    return out


def blueprint() -> Any:
    """The layout: 3D scene and camera side by side, joint angles and object state below."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="robot and scene (base frame)"),
                rrb.Spatial2DView(origin="/world/camera/image", name="robot camera"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/robot/joints", name="joint angles (rad, fingers m)"),
                rrb.TimeSeriesView(origin="/object/state", name="object state"),
            ),
            row_shares=[3, 1],
        ),
        collapse_panels=True,
    )


class TrialRecorder:
    """Logs one trial into a rerun stream, step by step (an ``on_step`` callback of the execution)."""

    def __init__(self, stream: Any, scene: RobotScene, camera_every: int = 2) -> None:
        import rerun as rr

        if camera_every < 1:
            from palmcast.trials.errors import TrialsError

            raise TrialsError(f"recording.py: camera_every={camera_every} must be >= 1")
        self.rr, self.stream, self.scene, self.camera_every = rr, stream, scene, camera_every
        self.paths = body_paths(scene)
        self.step = 0
        m = scene.model
        self.joints = [(n.split("/")[-1], int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]))
                       for n in (*ARM_JOINTS, *FINGER_JOINTS)]
        self.K = scene.camera_intrinsics()
        self.world_from_cam = scene.camera_to_base()
        self._log_static()
        self()  # the state before the first move

    def _log_static(self) -> None:
        rr, s, m = self.rr, self.stream, self.scene.model
        s.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for g in range(m.ngeom):
            if int(m.geom_group[g]) not in VISIBLE_GROUPS or float(m.geom_rgba[g][3]) == 0.0:
                continue
            arch = _geom_archetype(rr, m, g)
            if arch is None:
                continue
            path = f"{self.paths[int(m.geom_bodyid[g])]}/geom{g}"
            s.log(path, rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])), static=True)
            s.log(path, arch, static=True)
        w, h = self.scene.image_size
        t = self.world_from_cam
        s.log("/world/camera", rr.Transform3D(translation=t[:3, 3], mat3x3=t[:3, :3]), static=True)
        s.log("/world/camera/image", rr.Pinhole(image_from_camera=self.K, resolution=[w, h],
                                                camera_xyz=rr.ViewCoordinates.RDF), static=True)

    def __call__(self) -> None:
        """Log this control step: body poses, joints, object state, TCP; the camera every few steps."""
        rr, s, sc = self.rr, self.stream, self.scene
        d = sc.data
        s.set_time("step", sequence=self.step)
        s.set_time("sim_time", duration=float(d.time))
        for b, path in self.paths.items():
            if b == 0:
                continue
            s.log(path, rr.Transform3D(translation=d.xpos[b], quaternion=_xyzw(d.xquat[b])))
        for name, adr in self.joints:
            s.log(f"/robot/joints/{name}", rr.Scalars([float(d.qpos[adr])]))
        for k, v in sorted(state_scalars(sc.info, sc.object_state()).items()):
            s.log(f"/object/state/{k}", rr.Scalars([float(v)]))
        p, _ = sc.tcp_pose()
        s.log("/world/tcp", rr.Points3D([p], radii=0.008, colors=[EXECUTED]))
        if self.step % self.camera_every == 0:
            rgb, depth = sc.render_rgbd()
            s.log("/world/camera/image/rgb", rr.Image(rgb).compress(jpeg_quality=85))
            mm = np.clip(np.nan_to_num(depth, nan=0.0, posinf=0.0) * 1000.0, 0, 65535).astype(np.uint16)
            s.log("/world/camera/image/depth", rr.DepthImage(mm, meter=1000.0))
        self.step += 1

    def project(self, points: np.ndarray) -> np.ndarray:
        """Base-frame points (N, 3) to pixels (N, 2) through the true camera."""
        cam = (np.linalg.inv(self.world_from_cam) @ np.c_[points, np.ones(len(points))].T)[:3]  # (3, N)
        uv = self.K @ cam
        return (uv[:2] / np.maximum(uv[2:], 1e-6)).T


def log_summary(stream: Any, rec: TrialRecord, recorder: TrialRecorder | None) -> None:
    """What the policy saw and predicted, the paths, the object's state at start and end."""
    import rerun as rr

    r, obs = rec.result, rec.observation
    w, h = obs.calibration.image_size
    stream.set_time("step", sequence=0)
    stream.log("/camera/initial", rr.Image(obs.rgb))
    if obs.goal_rgb is not None:
        stream.log("/camera/goal", rr.Image(obs.goal_rgb))
    xy = np.nan_to_num(rec.trajectory[:, :2] * [w, h])  # (T, 2) pixels
    stream.log("/camera/initial/predicted", rr.LineStrips2D([xy], colors=[PREDICTED]))
    stream.log("/world/camera/image/predicted", rr.LineStrips2D([xy], colors=[PREDICTED], radii=1.5), static=True)
    for when, st in (("initial", r.initial_state), ("final", r.final_state)):
        for k, v in sorted(st.items()):
            stream.log(f"/object/{when}/{k}", rr.Scalars([float(v)]))
    ex = rec.execution
    if ex is not None:
        stream.log("/world/targets", rr.LineStrips3D([ex.targets], colors=[PREDICTED]), static=True)
        stream.log("/world/paths/predicted", rr.LineStrips3D([ex.targets], colors=[PREDICTED], radii=0.004), static=True)
        stream.log("/world/paths/executed", rr.LineStrips3D([ex.tcp_path], colors=[EXECUTED], radii=0.003), static=True)
        stream.log("/world/tcp_path", rr.LineStrips3D([ex.tcp_path], colors=[EXECUTED]), static=True)
        if recorder is not None and len(ex.tcp_path):
            stream.log("/world/camera/image/executed",
                       rr.LineStrips2D([recorder.project(np.asarray(ex.tcp_path))], colors=[EXECUTED], radii=1.5),
                       static=True)
    verdict = "success" if r.success else f"failed ({r.failure_mode})"
    stream.log("/trial", rr.TextDocument(f"{r.method} {r.table}/{r.cell}#{r.index} task {r.task} seed {r.seed}: {verdict}"),
               static=True)


def record_trial(path: Path, run: Callable[[Callable[[RobotScene], Callable[[], None]]], TrialRecord],
                 recording_id: str, camera_every: int = 2) -> TrialRecord:
    """Replay a trial with a recorder watching it and write the recording to ``path``.

    ``run(watch)`` runs the trial, calling ``watch(scene)`` once the scene exists and the
    returned callback after every control step (`palmcast.trials.runner.run_trial`'s ``watch``).
    """
    import rerun as rr

    stream = rr.RecordingStream("palmcast", recording_id=recording_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    stream.save(str(path), default_blueprint=blueprint())
    holder: dict[str, TrialRecorder] = {}

    def watch(scene: RobotScene) -> Callable[[], None]:
        holder["r"] = TrialRecorder(stream, scene, camera_every)
        return holder["r"]

    rec = run(watch)
    log_summary(stream, rec, holder.get("r"))
    stream.flush()
    stream.disconnect()
    return rec
