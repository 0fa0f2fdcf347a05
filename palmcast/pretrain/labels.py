"""Dense labels a renderer gives for free: which object kind and which part each pixel shows.

A pixel's geom comes from MuJoCo's segmentation render; the geom's name says the rest, by
the world's naming rule (``<object>/<role>``, `palmcast.world.objects.builder`):

- kinds: 0 background (floor, counter, wall, clutter, the robot), one id per object kind of the
  library (`palmcast.world.objects.OBJECT_KINDS`), and the human hand;
- parts: 0 background, 1 handle (bar, post, stem or knob-shaped handle), 2 knob (the toaster's
  dials), 3 lid (what moves to open: drawer fronts, door panel, toaster door and window), 4 body
  (the rest of an object), 5 surface (the counter or table the objects stand on).

These are the labels COCO-style and part datasets give a real backbone; nothing here is a contact
point, a trajectory or a task. The same mapping labels the robot's own views (for scoring only).
"""

from __future__ import annotations

import mujoco
import numpy as np

from palmcast.world.objects import OBJECT_KINDS

KINDS: tuple[str, ...] = ("background", *OBJECT_KINDS, "hand")
PARTS: tuple[str, ...] = ("background", "handle", "knob", "lid", "body", "surface")
HANDLE, KNOB, LID, BODY, SURFACE = 1, 2, 3, 4, 5
IGNORE = 255  # padding and pixels whose label is unknown: no loss, no score
SURFACES = ("counter", "table", "robot_table", "table_top")
LID_ROLES = ("_front", "front", "panel", "door_frame", "window")
HAND_PREFIXES = ("V_", "C_")


def geom_part(name: str) -> tuple[int, int]:
    """(kind id, part id) of a geom by its name."""
    if "/" in name:
        obj, role = name.split("/", 1)
        if obj not in OBJECT_KINDS:
            return 0, 0
        kind = KINDS.index(obj)
        if "handle" in role:
            return kind, HANDLE
        if role.startswith("dial"):
            return kind, KNOB
        if any(role == r or role.endswith(r) for r in LID_ROLES):
            return kind, LID
        return kind, BODY
    if name.startswith(HAND_PREFIXES):
        return KINDS.index("hand"), 0
    if name in SURFACES:
        return 0, SURFACE
    return 0, 0


def geom_tables(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(ngeom + 1,) uint8 kind and part per geom id, index 0 for "no geom" (segmentation id -1)."""
    kinds = np.zeros(model.ngeom + 1, np.uint8)
    parts = np.zeros(model.ngeom + 1, np.uint8)
    for g in range(model.ngeom):
        kinds[g + 1], parts[g + 1] = geom_part(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "")
    return kinds, parts


def segment(renderer: mujoco.Renderer, tables: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(kind, part) maps (H, W) uint8 of the scene last updated in ``renderer`` (``update_scene``)."""
    renderer.enable_segmentation_rendering()
    try:
        seg = renderer.render()
    finally:
        renderer.disable_segmentation_rendering()
    ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1) + 1
    return tables[0][ids], tables[1][ids]
