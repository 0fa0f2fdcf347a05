"""The trajectory forecaster: the CVAE model, its training, evaluation and figures."""
