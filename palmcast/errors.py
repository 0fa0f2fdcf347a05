"""The study's root exception: every error the study library raises derives from `PalmcastError`.

Each room keeps its own, more specific classes (`palmcast.deploy.errors.DeployError`,
`palmcast.trials.errors.TrialsError`, `palmcast.world.objects.WorldError`, ...); those that
report a bad value are also `ValueError`s. Catch `PalmcastError` to handle any of them.
A message names what to change — the parameter path (``trials.execute.depth_rule: ...``)
or the file — and what is valid.

The engine has its own root, `palmcast.engine.errors.EngineError`: the engine and the
study import nothing from each other (see the import contract in ``pyproject.toml``).
"""

from __future__ import annotations

__all__ = ["PalmcastError"]


class PalmcastError(Exception):
    """Root of every error raised by the study library (everything in `palmcast` but `palmcast.engine`)."""
