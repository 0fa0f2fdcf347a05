"""The experiment engine: spec, cache keys, store, runner, CLI.

It knows nothing of the study: it never imports the study modules, torch,
mujoco or cv2.
"""

from palmcast.engine.context import Shard, StageContext

__all__ = ["Shard", "StageContext"]
