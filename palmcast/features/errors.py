"""The one exception the features package raises."""

from palmcast.errors import PalmcastError


class FeaturesError(PalmcastError, ValueError):
    """A backbone, checkpoint or image the feature extractor cannot use; the message says what is valid."""
