"""The one exception the features package raises."""


class FeaturesError(ValueError):
    """A backbone, checkpoint or image the feature extractor cannot use; the message says what is valid."""
