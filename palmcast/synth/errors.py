"""The one exception root of ``palmcast.synth``."""

from __future__ import annotations

from palmcast.world.objects import WorldError

__all__ = ["SynthError"]


class SynthError(WorldError, ValueError):
    """Bad parameters or inputs given to the smoke-world synthesizer (the message says what is valid)."""
