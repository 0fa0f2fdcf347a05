"""Run one method's trials in the robot world: scene → observation → policy → deploy → score.

For every `TrialSpec` of the plan (`palmcast.trials.design`):

1. ``RobotScene.make(task, seed, preset)`` — the seeded randomized initial state,
   the same for every method (paired).
2. The observation: the initial RGB-D render from the fixed, calibrated camera
   with the robot stowed out of view (as the goal render is), and, in goal cells,
   the render of the same scene in its goal state.
3. ``policy.act`` → trajectory rows ``h`` (T, 8), which go through the same
   deploy path for every method (`palmcast.deploy.execute.execute_trajectory`:
   inverse projection with the calibration, IK, physics).
4. One `TrialResult` row: success under the cell's criterion (Table 1: any
   plausible change; Tables 2/3: the task's goal), the failure mode, the
   configuration reached (outcome tasks), initial and final object states.

Wall times never enter the rows (they go to the stage's metrics). Sharding:
`shard_specs` gives a shard its round-robin slice of the plan, after `shard_order`
has put the costly recorded trials first so that every shard gets its share.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from palmcast.config import build
from palmcast.deploy.errors import DeployInputError
from palmcast.deploy.execute import ExecuteParams, ExecutionResult, execute_trajectory
from palmcast.deploy.ik import PandaIK
from palmcast.deploy.inverse_projection import CameraCalibration
from palmcast.imaging.captions import with_caption
from palmcast.pretrain.labels import geom_tables, segment
from palmcast.trials.design import TrialSpec, plan
from palmcast.trials.errors import TrialsError
from palmcast.trials.movie import FrameRecorder
from palmcast.trials.policies import Observation, Policy
from palmcast.trials.results import TrialResult
from palmcast.trials.scene_flow import FlowParams
from palmcast.world.robot import FINGER_OPEN, STOW_Q, RobotScene, SceneParams
from palmcast.world.success import state_scalars

# The robot world's table top in the base frame (x range, y range), metres.
DEFAULT_TABLE_XY: tuple[tuple[float, float], tuple[float, float]] = ((-0.25, 1.15), (-0.85, 0.75))


def _fixed_camera() -> SceneParams:
    return SceneParams(randomize_camera=False)


@dataclass(frozen=True)
class TrialsConfig:
    """The trials stage's parameters (``trials`` in ``pipeline.yaml``), typed once by :meth:`from_params`.

    ``suites``: which suites to run (default: `design.DEFAULT_METHOD_SUITES`), one
    list for every method or ``{method: [suite, ...]}`` for some;
    ``scene``: the robot world (`SceneParams`; the camera is fixed —
    ``randomize_camera`` false — because one calibration serves every trial, as in the paper);
    ``execute``: the deploy path (`ExecuteParams`, with ``ik``: `IKParams`);
    ``scene_flow``: the scene-flow baseline (`palmcast.trials.scene_flow.FlowParams`);
    ``examples``: how many trials per cell to draw (initial image + predicted path);
    ``clips``: how many trials per cell to save as short GIFs of the robot camera
    (``clip_fps`` frames per simulated second; by default one per control step, the
    simulation's own frame rate; at the camera's full size).
    """

    trials_per_cell: int = 20
    table3_trials: int = 10
    seed: int = 0
    suites: tuple[str, ...] | dict[str, tuple[str, ...]] | None = None
    scene: SceneParams = field(default_factory=_fixed_camera)
    execute: ExecuteParams = field(default_factory=ExecuteParams)
    scene_flow: FlowParams = field(default_factory=FlowParams)
    table_xy: tuple[tuple[float, float], tuple[float, float]] = DEFAULT_TABLE_XY
    examples: int = 1
    clips: int = 0  # trials per cell to save as GIF clips (byte-stable)
    clip_fps: float | None = None  # None: the simulation's frame rate (one frame per control step)
    threads: int = 1  # torch and OpenCV threads per process (trials scale by shards, not threads)
    shards: int = 1  # read by the engine (``shards: trials.shards``); the runner ignores it

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes "trials."
        for name in ("trials_per_cell", "table3_trials", "threads"):
            if getattr(self, name) < 1:
                raise TrialsError(f"{name}: {getattr(self, name)} must be >= 1")
        if self.clips < 0:
            raise TrialsError(f"clips: {self.clips} must be >= 0")
        if self.clip_fps is not None and self.clip_fps <= 0:
            raise TrialsError(f"clip_fps: {self.clip_fps} must be > 0 (or null: the simulation's rate)")
        if self.scene.randomize_camera:
            raise TrialsError(
                "scene.randomize_camera: must be false (the trials use the one calibrated camera)"
            )

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str = "trials") -> TrialsConfig:
        """From the stage's params (plain JSON found at parameter path ``where``)."""
        p = dict(params)
        if isinstance(p.get("suites"), dict):
            p["suites"] = {str(m): tuple(v) for m, v in p["suites"].items()}
        elif p.get("suites") is not None:
            p["suites"] = tuple(p["suites"])
        if "table_xy" in p:
            (a, b), (c, d) = p["table_xy"]
            p["table_xy"] = ((float(a), float(b)), (float(c), float(d)))
        if isinstance(p.get("scene"), Mapping):
            p["scene"] = {"randomize_camera": False, **p["scene"]}
        return build(cls, p, where, TrialsError)

    def specs(self, method: str) -> list[TrialSpec]:
        """The method's trial plan (``suites``: one list for every method, or a per-method mapping)."""
        suites = self.suites.get(method) if isinstance(self.suites, dict) else self.suites
        return plan(method, self.trials_per_cell, self.table3_trials, self.seed, suites)


def shard_specs(specs: Sequence[TrialSpec], index: int, count: int) -> list[TrialSpec]:
    """Shard ``index`` of ``count``: a round-robin slice, so shards mix cells and stay balanced."""
    if not 0 <= index < count:
        raise TrialsError(f"shard {index} of {count}: need 0 <= index < count")
    return list(specs[index::count])


def shard_order(specs: Sequence[TrialSpec], clips: int) -> list[TrialSpec]:
    """``specs`` with the recorded trials (``index < clips``) first, for a round-robin shard split.

    A recorded trial renders a GIF frame at every control step, 10-15x the CPU of another
    trial. In plan order the recorded ones (index 0 of each cell, cells of 20 trials) all
    fall to shard 0 of 2, which then ran twice as long as shard 1; dealt first, they split
    evenly. Results do not depend on the order (each trial resets its scene; the CSV is sorted).
    """
    return [s for s in specs if s.index < clips] + [s for s in specs if s.index >= clips]


def _spatula_qadr(scene: RobotScene) -> int | None:
    if scene.spatula_body_id < 0:
        return None
    jid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_JOINT, "spatula/free")
    return int(scene.model.jnt_qposadr[jid])


@contextmanager
def _stowed(scene: RobotScene) -> Iterator[None]:
    """The initial state with the robot stowed (and a held spatula hidden); restores the state after."""
    d = scene.data
    qpos, qvel, ctrl = d.qpos.copy(), d.qvel.copy(), d.ctrl.copy()
    scene.set_robot(np.asarray(STOW_Q), FINGER_OPEN)
    adr = _spatula_qadr(scene)
    if adr is not None:
        d.qpos[adr + 2] = -0.5  # under the table, out of view (as in the goal render)
    mujoco.mj_forward(scene.model, d)
    try:
        yield
    finally:
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
        mujoco.mj_forward(scene.model, d)


def render_initial(scene: RobotScene) -> tuple[np.ndarray, np.ndarray]:
    """RGB-D of the initial state with the robot stowed (and a held spatula hidden); restores the state."""
    with _stowed(scene):
        return scene.render_rgbd()


def initial_parts(scene: RobotScene) -> tuple[np.ndarray, np.ndarray]:
    """(kind, part) maps (H, W) uint8 of the image `render_initial` renders (`palmcast.pretrain.labels`)."""
    with _stowed(scene):
        r = scene.renderer()
        r.update_scene(scene.data, camera="robot_camera")
        return segment(r, geom_tables(scene.model))


def observe(scene: RobotScene, spec: TrialSpec, calib: CameraCalibration, needs_goal: bool) -> Observation:
    """What the policy sees: the initial render (and the goal render in goal cells)."""
    rgb, depth = render_initial(scene)
    goal_rgb = goal_depth = None
    if needs_goal:
        if not spec.uses_goal:
            raise TrialsError(
                f"trials.suites: cell {spec.cell.key} gives no goal image, but this policy needs one; "
                "run goal-conditioned methods on goal cells (suites table2 and table3)"
            )
        goal_rgb, goal_depth = scene.render_goal_rgbd()
    return Observation(rgb, depth, calib, spec.task, spec.seed, goal_rgb, goal_depth, scene)


def check_calibration(scene: RobotScene, calib: CameraCalibration) -> None:
    """The calibration must describe this scene's camera image size."""
    if tuple(calib.image_size) != tuple(scene.image_size):
        raise TrialsError(
            f"trials.scene.width/height: the scene's image size {scene.image_size} differs from the calibration's "
            f"{calib.image_size}; set calibrate.width/height and trials.scene.width/height alike"
        )


@dataclass
class TrialRecord:
    """A trial's result plus what recordings and example figures need."""

    result: TrialResult
    observation: Observation
    trajectory: np.ndarray  # (T, 8)
    execution: ExecutionResult | None  # None: the trajectory could not be deployed
    seconds: float  # wall
    invalid: str = ""  # why the trajectory could not be deployed
    cpu_seconds: float = 0.0  # this process's CPU time (all threads), robust to other load
    frames: list[np.ndarray] = field(default_factory=list)  # the trial clip's frames, when recorded
    frame_rate: float = 0.0  # frames per simulated second of ``frames``


def run_trial(
    method: str,
    spec: TrialSpec,
    policy: Policy,
    calib: CameraCalibration,
    cfg: TrialsConfig,
    ik: PandaIK | None = None,
    watch: Callable[[RobotScene], Callable[[], None]] | None = None,
) -> TrialRecord:
    """One trial from scene build to score.

    ``watch(scene)``, when given, is called once the policy has acted and returns a callback
    run after every control step (a recording); it must only read the simulation.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    scene = RobotScene.make(spec.task, spec.seed, cfg.scene, preset=spec.cell.scene)
    check_calibration(scene, calib)
    obs = observe(scene, spec, calib, policy.needs_goal)
    h = np.asarray(policy.act(obs), float)
    if h.ndim != 2 or h.shape[1] != 8:
        raise TrialsError(f"runner.py: policy {policy.name} returned shape {h.shape}; trajectories are (T, 8)")
    base = dict(method=method, table=spec.cell.table, cell=spec.cell.name, index=spec.index,
                task=spec.task, seed=spec.seed)
    fps = cfg.clip_fps or 1.0 / (scene.model.opt.timestep * cfg.execute.control_every)
    recorder = FrameRecorder(scene, fps) if spec.index < cfg.clips else None
    on_step = _both(recorder, watch(scene) if watch is not None else None)
    try:
        ex = execute_trajectory(scene, h, calib, cfg.execute, obs.depth, spec.cell.criterion, ik, on_step)
    except DeployInputError as e:
        # A trajectory the camera model cannot deploy (s <= 0, a ray that misses the table, NaN):
        # the robot does not move, so the trial fails without contact.
        still = state_scalars(scene.info, scene.object_state())
        result = TrialResult(**base, success=False, failure_mode="no_contact", initial_state=still, final_state=still)
        return TrialRecord(result, obs, h, None, time.perf_counter() - t0, str(e), time.process_time() - c0)
    mode = ex.failure_mode
    if not ex.success and spec.cell.criterion == "change" and mode == "wrong_goal":
        mode = "stuck"  # Table 1 has no goal: an implausible change counts as stuck (paper: two modes)
    result = TrialResult(
        **base,
        success=bool(ex.success),
        failure_mode="" if ex.success else mode,
        outcome=tuple(ex.outcome),
        initial_state=state_scalars(scene.info, ex.initial_state),
        final_state=state_scalars(scene.info, ex.final_state),
    )
    return TrialRecord(result, obs, h, ex, time.perf_counter() - t0, "", time.process_time() - c0,
                       recorder.frames if recorder else [], recorder.fps if recorder else 0.0)


def _both(a: Callable[[], None] | None, b: Callable[[], None] | None) -> Callable[[], None] | None:
    """One step callback calling ``a`` then ``b`` (either may be absent)."""
    if a is None or b is None:
        return a or b

    def step() -> None:
        a()
        b()

    return step


def run_trials(
    method: str,
    specs: Iterable[TrialSpec],
    policy: Policy,
    calib: CameraCalibration,
    cfg: TrialsConfig,
    progress: Callable[[Iterable[TrialSpec]], Iterator[TrialSpec]] | None = None,
    on_record: Callable[[TrialRecord], None] | None = None,
) -> tuple[list[TrialResult], list[tuple[float, float]]]:
    """Run ``specs`` in order; returns the results and each trial's (wall, CPU) seconds."""
    ik = PandaIK(cfg.execute.ik)
    results, seconds = [], []
    items = progress(specs) if progress else specs
    for spec in items:
        rec = run_trial(method, spec, policy, calib, cfg, ik)
        results.append(rec.result)
        seconds.append((rec.seconds, rec.cpu_seconds))
        if on_record is not None:
            on_record(rec)
    return results, seconds


def draw_example(rec: TrialRecord, path: Path) -> None:
    """The initial image with the executed trajectory's pixel path (red) and its start (green); PNG."""
    img = cv2.cvtColor(rec.observation.rgb, cv2.COLOR_RGB2BGR)
    w, h = rec.observation.calibration.image_size
    xy = np.nan_to_num(rec.trajectory[:, :2] * [w, h], nan=-1.0).clip(-10 * w, 10 * w)
    pts = np.round(xy).astype(np.int32)  # (T, 2)
    cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, (40, 40, 230), 2, cv2.LINE_AA)
    cv2.circle(img, tuple(int(v) for v in pts[0]), 4, (40, 200, 40), -1, cv2.LINE_AA)
    r = rec.result
    label = f"{r.method} {r.cell}#{r.index} {'ok' if r.success else r.failure_mode}"
    cv2.imwrite(str(path), with_caption(img, label))  # caption above the image, not on it
