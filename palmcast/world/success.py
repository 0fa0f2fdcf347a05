"""The paper's success criteria, measured from the simulation state; failure modes.

Every threshold lives in :data:`THRESHOLDS` (and is printed by
:func:`thresholds_table` for the report).

**Articulations** (drawers, door, toaster): the opening ``f = q / q_max`` as a
fraction of the joint's range (0 closed, 1 fully open). The paper: the state
changed from closed to open or open to closed.

- ``open_*`` succeeds when ``f_end ≥ open_min`` and ``f_end − f_start ≥ min_change``;
- ``close_*`` succeeds when ``f_end ≤ closed_max`` and ``f_start − f_end ≥ min_change``.

**Bowl**: moved to a different place without toppling — planar displacement of
the bowl ``≥ bowl_min_move`` and its tilt ``≤ bowl_max_tilt`` at the end.

**Veggies**: at least ``veggie_fraction`` of the pieces moved by
``≥ veggie_min_move`` (planar).

**Goals** (goal-conditioned cells): for articulations the task's own criterion
(its goal is the open or closed state); for the bowl and veggies the criterion
plus progress towards the goal place: the distance of the bowl (of the pieces'
centroid) to the goal shrinks to at most ``goal_progress`` of its initial value.

**Failure modes** of a failed trial: ``no_contact`` (the robot, or the tool it
holds, never touched the object), ``wrong_goal`` (the object did change — it
reached another task's outcome, moved ``≥ min_change`` the wrong way, or, for the
bowl and veggies, moved plausibly but not to the goal place — but not towards this
task's goal), else ``stuck`` (touched, but it did not move enough).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from palmcast.world.objects import ObjectInfo, ObjectState, WorldError, tilt_angle

__all__ = [
    "FAILURE_MODES",
    "THRESHOLDS",
    "SuccessError",
    "Thresholds",
    "classify_failure",
    "goal_reached",
    "object_tasks",
    "outcomes",
    "state_scalars",
    "task_success",
    "thresholds_table",
]

FAILURE_MODES: tuple[str, ...] = ("no_contact", "stuck", "wrong_goal")


class SuccessError(WorldError, ValueError):
    """A task, state or threshold given to the success criteria is invalid."""


@dataclass(frozen=True)
class Thresholds:
    """All success thresholds (fractions of a joint's range, metres, radians)."""

    open_min: float = 0.35
    closed_max: float = 0.15
    min_change: float = 0.20
    bowl_min_move: float = 0.05
    bowl_max_tilt: float = float(np.deg2rad(30.0))
    veggie_min_move: float = 0.02
    veggie_fraction: float = 0.5
    goal_progress: float = 0.5

    def __post_init__(self) -> None:
        if not 0 <= self.closed_max < self.open_min <= 1:
            raise SuccessError(
                f"success.py: need 0 <= closed_max < open_min <= 1, got {self.closed_max}, {self.open_min}"
            )


THRESHOLDS = Thresholds()

_TASKS_BY_KIND: dict[str, tuple[str, ...]] = {
    "drawers": ("open_top_drawer", "close_top_drawer", "open_bottom_drawer", "close_bottom_drawer"),
    "door": ("open_door", "close_door"),
    "toaster": ("open_toaster", "close_toaster"),
    "bowl": ("move_bowl",),
    "veggies": ("move_veggies",),
}


def object_tasks(kind: str) -> tuple[str, ...]:
    """The tasks defined on an object kind."""
    if kind not in _TASKS_BY_KIND:
        raise SuccessError(
            f"success.py: unknown object kind {kind!r}; valid: {', '.join(_TASKS_BY_KIND)}"
        )
    return _TASKS_BY_KIND[kind]


def _role(task: str) -> str:
    if "top_drawer" in task:
        return "top"
    if "bottom_drawer" in task:
        return "bottom"
    return "hinge"


def _fraction(info: ObjectInfo, state: ObjectState, role: str) -> float:
    lo, hi = info.joint_ranges[role]
    return (state.joints[role] - lo) / (hi - lo)


def _planar(pose: np.ndarray) -> np.ndarray:
    return np.asarray(pose[:2], float)


def _pieces(state: ObjectState) -> list[str]:
    return sorted(k for k in state.poses if k.startswith("piece"))


def task_success(
    task: str,
    info: ObjectInfo,
    initial: ObjectState,
    final: ObjectState,
    th: Thresholds = THRESHOLDS,
) -> bool:
    """Whether ``task``'s criterion holds between the initial and the final state."""
    if task not in _TASKS_BY_KIND.get(info.kind, ()):
        raise SuccessError(
            f"success.py: task {task!r} is not defined on a {info.kind}; valid: {', '.join(object_tasks(info.kind))}"
        )
    if info.kind in ("drawers", "door", "toaster"):
        role = _role(task)
        f0, f1 = _fraction(info, initial, role), _fraction(info, final, role)
        if task.startswith("open"):
            return f1 >= th.open_min and f1 - f0 >= th.min_change
        return f1 <= th.closed_max and f0 - f1 >= th.min_change
    if info.kind == "bowl":
        moved = np.linalg.norm(_planar(final.poses["bowl"]) - _planar(initial.poses["bowl"]))
        return bool(
            moved >= th.bowl_min_move and tilt_angle(final.poses["bowl"]) <= th.bowl_max_tilt
        )
    names = _pieces(initial)
    moved = sum(
        np.linalg.norm(_planar(final.poses[k]) - _planar(initial.poses[k])) >= th.veggie_min_move
        for k in names
    )
    return bool(names) and moved >= th.veggie_fraction * len(names)


def outcomes(
    info: ObjectInfo, initial: ObjectState, final: ObjectState, th: Thresholds = THRESHOLDS
) -> tuple[str, ...]:
    """The tasks of this object whose criterion holds (Table 1 counts any of them as success)."""
    return tuple(t for t in object_tasks(info.kind) if task_success(t, info, initial, final, th))


def goal_reached(
    task: str,
    info: ObjectInfo,
    initial: ObjectState,
    final: ObjectState,
    goal_offset: tuple[float, float] = (0.0, 0.0),
    th: Thresholds = THRESHOLDS,
) -> bool:
    """Whether the goal of ``task`` was reached (``goal_offset``: the free object's planar goal displacement)."""
    ok = task_success(task, info, initial, final, th)
    if info.kind in ("drawers", "door", "toaster") or not ok:
        return ok
    off = np.asarray(goal_offset, float)
    keys = ["bowl"] if info.kind == "bowl" else _pieces(initial)
    c0 = np.mean([_planar(initial.poses[k]) for k in keys], axis=0)
    c1 = np.mean([_planar(final.poses[k]) for k in keys], axis=0)
    d0 = float(np.linalg.norm(off))
    if d0 < 1e-9:
        return ok
    return float(np.linalg.norm(c0 + off - c1)) <= th.goal_progress * d0


def classify_failure(
    task: str,
    info: ObjectInfo,
    initial: ObjectState,
    final: ObjectState,
    contact: bool,
    success: bool,
    th: Thresholds = THRESHOLDS,
) -> str:
    """``""`` for a success, else ``no_contact``, ``wrong_goal`` or ``stuck`` (module docstring)."""
    if success:
        return ""
    if not contact:
        return "no_contact"
    others = [t for t in outcomes(info, initial, final, th) if t != task]
    if others:
        return "wrong_goal"
    if info.kind in ("bowl", "veggies") and task_success(task, info, initial, final, th):
        # it moved plausibly, yet the trial failed: only the goal criterion fails such a
        # move, so it went somewhere other than the goal place (the paper's third mode)
        return "wrong_goal"
    if info.kind in ("drawers", "door", "toaster"):
        role = _role(task)
        df = _fraction(info, final, role) - _fraction(info, initial, role)
        wrong_way = -df if task.startswith("open") else df
        if wrong_way >= th.min_change:
            return "wrong_goal"
    return "stuck"


def state_scalars(info: ObjectInfo, state: ObjectState) -> dict[str, float]:
    """Flat scalars for result tables: joint values by role; free bodies' ``x``, ``y``, ``tilt``."""
    out: dict[str, float] = {k: float(v) for k, v in sorted(state.joints.items())}
    for k in sorted(state.poses):
        pose = state.poses[k]
        out[f"{k}_x"], out[f"{k}_y"] = float(pose[0]), float(pose[1])
        out[f"{k}_tilt"] = tilt_angle(pose)
    return out


def thresholds_table(th: Thresholds = THRESHOLDS) -> str:
    """The thresholds as a Markdown table (for the report)."""
    rows = ["| threshold | value |", "|---|---|"]
    rows += [f"| {k} | {v:.4g} |" for k, v in asdict(th).items()]
    return "\n".join(rows)
