"""Where the study computes: the torch device a stage runs on, chosen once and recorded."""
