"""The smoke world's own "ImageNet": a randomised corpus of this world's renders with free dense
labels (object kind, part, depth), and the pretraining of a frozen image backbone on it."""
