"""Image utilities shared by every room that draws for a person: captions on figures, sheets and clips."""
