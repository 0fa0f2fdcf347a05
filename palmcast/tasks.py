"""The study's ten tasks over five objects: one vocabulary for every world, the trials and the report.

Pure Python, so the report can read it without importing a simulator.
"""

from __future__ import annotations

__all__ = ["OBJECTS", "TASKS", "TASK_OBJECT"]

TASKS: tuple[str, ...] = (
    "open_top_drawer",
    "close_top_drawer",
    "open_bottom_drawer",
    "close_bottom_drawer",
    "open_door",
    "close_door",
    "open_toaster",
    "close_toaster",
    "move_bowl",
    "move_veggies",
)
OBJECTS: tuple[str, ...] = ("drawers", "door", "toaster", "bowl", "veggies")
TASK_OBJECT: dict[str, str] = {t: ("drawers" if "drawer" in t else t.rsplit("_", 1)[1]) for t in TASKS}
