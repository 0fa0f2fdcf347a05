"""The experiment engine: spec, cache keys, store, runner, CLI.

It knows nothing of the study: it never imports the study modules, torch,
mujoco or cv2.
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from palmcast.engine.context import Shard, StageContext

__all__ = ["Shard", "StageContext"]


def __getattr__(name: str) -> Any:
    # Lazy, so that the CLI's fast paths (status, no-op run) do not import logging etc.
    if name in __all__:
        from palmcast.engine import context

        return getattr(context, name)
    raise AttributeError(f"module 'palmcast.engine' has no attribute {name!r}")
