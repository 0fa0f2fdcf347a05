"""The calibration gate: every figure against its threshold; one error names all failures.

Thresholds are parameters (`Thresholds`); the defaults are 0.5 px for
reprojection, 1 cm for camera position, 1° for camera rotation and table tilt,
1 cm for the table height, 1 % for focal length (simulation only, where the
true camera is known).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from palmcast.calibration.errors import CalibrationGateError, CalibrationInputError
from palmcast.config import build


@dataclass(frozen=True)
class Thresholds:
    """Upper bounds of the gated figures."""

    reprojection_px: float = 0.5
    position_m: float = 0.01
    rotation_deg: float = 1.0
    table_offset_m: float = 0.01
    table_tilt_deg: float = 1.0
    focal_rel: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not value > 0:
                raise CalibrationInputError(f"{f.name}: must be a positive number, got {value!r}")

    @classmethod
    def from_dict(cls, values: dict, where: str = "thresholds") -> Thresholds:
        """From params found at parameter path ``where``; unknown keys are an error that lists the valid ones."""
        return build(cls, values, where, CalibrationInputError)

    def to_dict(self) -> dict[str, float]:
        """Plain JSON types."""
        return {k: float(v) for k, v in asdict(self).items()}


# Which threshold bounds each figure, and how to print it (unit, scale).
FIGURES: dict[str, tuple[str, str, float, str]] = {
    # figure name: (threshold field, printed unit, scale to printed unit, description)
    "intrinsics_rms_px": ("reprojection_px", "px", 1.0, "intrinsic reprojection RMS"),
    "extrinsics_rms_px": ("reprojection_px", "px", 1.0, "known-board reprojection RMS"),
    "cross_check_position_m": ("position_m", "cm", 100.0, "OpenCV vs pycolmap camera position"),
    "cross_check_rotation_deg": ("rotation_deg", "deg", 1.0, "OpenCV vs pycolmap camera rotation"),
    "table_offset_m": ("table_offset_m", "cm", 100.0, "table height offset"),
    "table_tilt_deg": ("table_tilt_deg", "deg", 1.0, "table plane tilt"),
    "truth_position_m": ("position_m", "cm", 100.0, "camera position error vs the true camera"),
    "truth_rotation_deg": ("rotation_deg", "deg", 1.0, "camera rotation error vs the true camera"),
    "truth_focal_rel": ("focal_rel", "%", 100.0, "focal length error vs the true camera"),
    "verify_rms_px": ("reprojection_px", "px", 1.0, "verification reprojection RMS"),
    "verify_position_m": ("position_m", "cm", 100.0, "camera position moved since calibration"),
    "verify_rotation_deg": ("rotation_deg", "deg", 1.0, "camera rotation changed since calibration"),
    "verify_table_offset_m": ("table_offset_m", "cm", 100.0, "verification table height offset"),
    "verify_table_tilt_deg": ("table_tilt_deg", "deg", 1.0, "verification table plane tilt"),
}


@dataclass(frozen=True)
class GateResult:
    """Each figure with its bound; ``failures`` holds one readable line per figure out of bounds."""

    figures: dict[str, float]
    limits: dict[str, float]
    failures: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """True when every figure is within its bound."""
        return not self.failures


def evaluate(figures: dict[str, float], thresholds: Thresholds) -> GateResult:
    """Compare each figure (absolute value) with its threshold; unknown figure names are an error."""
    unknown = sorted(set(figures) - set(FIGURES))
    if unknown:
        raise CalibrationInputError(f"gate: unknown figures {unknown}; valid: {sorted(FIGURES)}")
    limits: dict[str, float] = {}
    failures: list[str] = []
    for name, value in figures.items():
        field, unit, scale, text = FIGURES[name]
        limit = float(getattr(thresholds, field))
        limits[name] = limit
        if not abs(value) <= limit:  # also catches NaN
            failures.append(
                f"{name} ({text}) {abs(value) * scale:.3g} {unit} exceeds {limit * scale:.3g} {unit}"
            )
    return GateResult(dict(figures), limits, tuple(failures))


def enforce(result: GateResult, where: str = "calibration") -> None:
    """Raise `CalibrationGateError` naming every figure out of bounds (one line)."""
    if result.failures:
        raise CalibrationGateError(f"{where}: gate failed: " + "; ".join(result.failures))
