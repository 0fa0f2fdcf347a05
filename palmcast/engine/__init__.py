"""The experiment engine: spec, cache keys, store, runner, CLI.

It knows nothing of the study: it never imports the study modules, torch,
mujoco or cv2.
"""

from __future__ import annotations

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (fastpath.py imports nothing it need not)
if TYPE_CHECKING:
    from typing import Any

    from palmcast.engine.context import Shard, StageContext

__all__ = ["Shard", "StageContext"]


def __getattr__(name: str) -> Any:
    # Lazy, so that the CLI's fast paths (status, no-op run) do not import logging etc.
    if name in __all__:
        from palmcast.engine import context

        return getattr(context, name)
    raise AttributeError(f"module 'palmcast.engine' has no attribute {name!r}")
