"""calibrate: the camera calibration that gates the trials.

Params: ``source`` = ``robot`` (render the board in the robot world),
``minimal`` (a table, the robot camera and the board) or ``folder`` (real
images in input ``images``, layout in `palmcast.calibration.real_images`);
the other keys are `palmcast.calibration.simulated.SimConfig`'s (``folder``
reads ``board``, ``settings`` and ``thresholds`` only; the board may also come
from the folder's pose file). Output ``calibration``: a directory holding
``calibration.json`` (K, dist, camera_to_base 4×4 with OpenCV camera axes,
image size, every figure, its threshold, the gate's verdict). The stage fails,
and so no trial runs, when a figure is out of bounds.
"""

from __future__ import annotations

from pathlib import Path

from palmcast.calibration import CalibrationInputError, enforce
from palmcast.calibration.real_images import calibrate_folder
from palmcast.calibration.simulated import SimConfig, calibrate_in_simulation
from palmcast.engine import StageContext

SOURCES = ("robot", "minimal", "folder")


def run(ctx: StageContext) -> None:
    """Calibrate, gate, write ``calibration/calibration.json``."""
    params = dict(ctx.params)
    source = params.get("source", "robot")
    if source not in SOURCES:
        raise CalibrationInputError(f"calibrate.source: {source!r} is not one of {', '.join(SOURCES)}")
    if source == "folder":
        if "images" not in ctx.inputs:
            raise CalibrationInputError("calibrate.inputs.images: source 'folder' needs it bound in pipeline.yaml")
        calibration, gate, thresholds = calibrate_folder(Path(ctx.inputs["images"]), params)
        extra = {"source": "folder"}
    else:
        config = SimConfig.from_params({k: v for k, v in params.items() if k != "source"}
                                       | {"scene": source})
        outcome = calibrate_in_simulation(
            config, lambda items: ctx.progress(items, total=len(items), desc="calibrate: views"))
        calibration, gate, thresholds = outcome.calibration, outcome.gate, config.thresholds
        extra = {"source": source, "true_camera_to_base": outcome.true_camera.T_base_cam.tolist(),
                 "true_K": outcome.true_camera.K.tolist()}
    calibration.figures = dict(gate.figures)
    ctx.log_metrics(**{k: float(v) for k, v in sorted(gate.figures.items())},
                    gate_passed=gate.passed)
    enforce(gate, "calibrate")
    out = ctx.outputs["calibration"]
    out.mkdir(parents=True, exist_ok=True)
    calibration.save(out / "calibration.json", extra | {
        "thresholds": thresholds.to_dict(),
        "limits": {k: float(v) for k, v in sorted(gate.limits.items())},
        "gate": {"passed": gate.passed, "failures": list(gate.failures)},
    })
