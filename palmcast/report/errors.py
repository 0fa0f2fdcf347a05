"""The one exception of `palmcast.report`."""

from __future__ import annotations

from palmcast.errors import PalmcastError


class ReportError(PalmcastError):
    """A report input is missing or malformed; the message names the file and what is valid."""
