"""The one exception of `palmcast.trials` (and `palmcast.trials.scene_flow`)."""

from __future__ import annotations

from palmcast.errors import PalmcastError


class TrialsError(PalmcastError):
    """A trial plan, policy or results table is invalid; the message says what is valid."""
