"""The whole calibration in simulation: render, calibrate, verify the trials' camera, gate.

`SimConfig` holds every knob (from the stage's params). `calibrate_in_simulation`
renders a capture in the robot world (or the minimal scene), calibrates it,
then renders the known boards and the table again from the camera *as the
trials will see it* (the calibrated camera, optionally moved by
``verify_shift_m``/``verify_turn_deg`` to show the gate at work) and checks
the stored calibration against it and against the true camera.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from palmcast.calibration.board_scene import (
    CAMERA_NAME,
    TABLE_NAME,
    BoardRenderer,
    CameraRig,
    known_board_poses,
    minimal_scene,
    robot_board_scene,
    sample_view_poses,
    simulate_capture,
)
from palmcast.calibration.charuco import BoardSpec
from palmcast.calibration.errors import CalibrationInputError
from palmcast.calibration.gate import GateResult, Thresholds, evaluate
from palmcast.calibration.procedure import Calibration, Settings, calibrate, truth_figures, verify
from palmcast.config import build

SCENES = ("robot", "minimal")


@dataclass(frozen=True)
class SimConfig:
    """Knobs of a simulated calibration; defaults are the stage's defaults."""

    scene: str = "robot"  # robot: palmcast.world.robot; minimal: table + camera + board
    task: str = "open_top_drawer"  # which robot scene (the object on the table)
    scene_seed: int = 0
    camera_seed: int | None = None  # None: the nominal camera pose; else robot_camera.sample_pose
    width: int = 320  # image size and vertical fov: must match the trials' robot camera
    height: int = 240
    fovy: float = 45.0
    views: int = 18
    view_distance: tuple[float, float] = (0.25, 0.5)  # metres from the camera
    view_max_tilt_deg: float = 35.0
    seed: int = 0  # view poses
    known_distance: float = 0.4
    known_tilts_deg: tuple[tuple[float, float], ...] = ((0.0, 0.0), (25.0, 0.0), (0.0, 25.0),
                                                        (-25.0, 0.0))
    verify_shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    verify_turn_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    board: BoardSpec = field(default_factory=BoardSpec)
    settings: Settings = field(default_factory=Settings)
    thresholds: Thresholds = field(default_factory=Thresholds)

    def __post_init__(self) -> None:
        # messages start with the field's name: palmcast.config.build prefixes the path (calibrate.)
        if self.scene not in SCENES:
            raise CalibrationInputError(f"scene: {self.scene!r} is not one of {', '.join(SCENES)}")
        for name in ("width", "height"):
            if getattr(self, name) < 16:
                raise CalibrationInputError(f"{name}: {getattr(self, name)} px is too small; need >= 16")
        if not 10.0 <= self.fovy <= 120.0:
            raise CalibrationInputError(f"fovy: {self.fovy} is outside [10, 120] degrees")
        if self.views < self.settings.min_views:
            raise CalibrationInputError(
                f"views: {self.views} is below settings.min_views={self.settings.min_views}"
            )
        lo, hi = self.view_distance
        if not 0.05 < lo < hi:
            raise CalibrationInputError(f"view_distance: must be [near, far] with 0.05 < near < far, "
                                        f"got {list(self.view_distance)}")

    @classmethod
    def from_params(cls, params: dict) -> SimConfig:
        """From a stage's params (plain JSON); unknown keys are an error listing the valid ones."""
        p = dict(params)
        p.pop("source", None)
        for key in ("board", "settings", "thresholds"):
            if key in p and p[key] is None:
                p[key] = {}
        for key in ("view_distance", "verify_shift_m", "verify_turn_deg"):
            if key in p:
                p[key] = tuple(float(v) for v in p[key])
        if "known_tilts_deg" in p:
            p["known_tilts_deg"] = tuple((float(a), float(b)) for a, b in p["known_tilts_deg"])
        return build(cls, p, "calibrate", CalibrationInputError)


@dataclass
class SimOutcome:
    """The calibration, every gated figure, and the gate's verdict."""

    calibration: Calibration
    gate: GateResult
    true_camera: CameraRig


def _scene(config: SimConfig) -> tuple[BoardRenderer, CameraRig, list[str]]:
    from palmcast.world import robot_camera

    pose = None
    if config.camera_seed is not None:
        pose = robot_camera.sample_pose(np.random.default_rng(config.camera_seed))
    if config.scene == "robot":
        from palmcast.world.robot import SceneParams

        params = SceneParams(width=config.width, height=config.height, fovy=config.fovy,
                             randomize_camera=False)
        scene, rig = robot_board_scene(config.board, config.task, config.scene_seed, pose, params)
        renderer = BoardRenderer(scene.model, config.board, "robot_camera", rig.image_size,
                                 data=scene.data)
        return renderer, rig, ["table"]
    pose = (pose or robot_camera.nominal_pose()).in_base()
    rig = CameraRig.from_rotation(pose.position, pose.rotation(), config.fovy,
                                  (config.width, config.height))
    model = minimal_scene(rig, config.board).compile()
    return BoardRenderer(model, config.board, CAMERA_NAME, rig.image_size), rig, [TABLE_NAME]


def calibrate_in_simulation(config: SimConfig, progress: Callable | None = None) -> SimOutcome:
    """Calibrate the simulated camera, verify it as the trials will see it, and gate.

    ``progress`` wraps the list of view poses while they render (e.g. a progress bar).
    """
    renderer, rig, table = _scene(config)
    try:
        rng = np.random.default_rng(config.seed)
        view_poses = sample_view_poses(rig, config.board, config.views, rng, config.view_distance,
                                       config.view_max_tilt_deg)
        known = known_board_poses(rig, config.board, config.known_distance, config.known_tilts_deg)
        capture = simulate_capture(renderer, view_poses, known, table, progress=progress)
        calibration = calibrate(capture, config.board, config.settings)
        trial_camera = rig.moved(config.verify_shift_m, config.verify_turn_deg)
        renderer.set_camera(trial_camera)
        fresh = simulate_capture(renderer, [], known, table)
    finally:
        renderer.close()
    figures = dict(calibration.figures)
    figures |= verify(calibration, fresh, config.settings)
    figures |= truth_figures(calibration, trial_camera.K, trial_camera.T_base_cam)
    return SimOutcome(calibration, evaluate(figures, config.thresholds), trial_camera)
