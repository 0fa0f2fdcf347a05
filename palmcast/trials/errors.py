"""The one exception of `palmcast.trials` (and `palmcast.trials.scene_flow`)."""

from __future__ import annotations


class TrialsError(Exception):
    """A trial plan, policy or results table is invalid; the message says what is valid."""
