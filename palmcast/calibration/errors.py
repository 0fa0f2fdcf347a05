"""The calibration package's exceptions: one root, one subclass per way to fail."""

from __future__ import annotations

from palmcast.errors import PalmcastError


class CalibrationError(PalmcastError):
    """Root of every error raised by `palmcast.calibration`."""


class BoardDetectionError(CalibrationError):
    """Too few board corners were found in an image (or in too few images)."""


class CalibrationInputError(CalibrationError):
    """A folder, image or pose file given to calibration is missing or malformed."""


class CalibrationGateError(CalibrationError):
    """A calibration figure is out of bounds; the message names each one."""
