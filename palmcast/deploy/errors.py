"""The deploy package's exceptions: one root, one subclass per kind of problem."""

from __future__ import annotations

from palmcast.errors import PalmcastError

__all__ = ["DeployError", "DeployInputError", "IKError"]


class DeployError(PalmcastError):
    """Root of every error raised by ``palmcast.deploy``."""


class DeployInputError(DeployError, ValueError):
    """A trajectory, calibration or parameter handed to deploy is malformed."""


class IKError(DeployError):
    """The IK problem is ill-posed (unknown frame, bad tolerance); unreachable targets are *reported*, not raised."""
