"""A video's timeline: idle time, hand transits (in and out of view) and the scripted actions in between.

:func:`build_timeline` scripts a video's task list from its initial state;
:meth:`Timeline.at` gives, at any video time, the palm frame, fingers, object
state, the point the person attends to and which action (if any) is running.
Between two actions the hand goes back to a rest pose below the counter's
front edge (out of view) when the gap is long enough, so recordings hold
frames without a detectable hand, as real ones do.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from palmcast.synth.script import Action, WorldState, build_action, min_jerk, slerp
from palmcast.synth.vocabulary import task as get_task
from palmcast.world.human_hand import FINGER_JOINTS, GRIPS, hand_rotation
from palmcast.world.kitchen import Kitchen

__all__ = ["FrameSpec", "Timeline", "build_timeline"]

_RELAXED = np.array([GRIPS["relaxed"][j] for j in FINGER_JOINTS])


@dataclass(frozen=True)
class FrameSpec:
    """What the world looks like at one instant."""

    palm_pos: np.ndarray  # (3,) world
    palm_quat: np.ndarray  # (4,) canonical hand rotation, world
    fingers: np.ndarray  # (22,) FINGER_JOINTS order
    state: WorldState
    focus: np.ndarray  # (3,) world point the head attends to
    action: int  # index into Timeline.actions, or -1 between actions
    slot: float = 0.0  # which action's viewpoint the head is at: k in action k, k-1 .. k in the gap before it


@dataclass
class _Gap:
    t0: float
    t1: float
    start: tuple[np.ndarray, np.ndarray]
    end: tuple[np.ndarray, np.ndarray]
    rest: tuple[np.ndarray, np.ndarray] | None
    focus0: np.ndarray
    focus1: np.ndarray
    state: WorldState


@dataclass
class Timeline:
    """The scripted video: ``actions`` in time order, gaps between them, total ``duration`` (s)."""

    actions: list[Action]
    gaps: list[_Gap]
    duration: float
    initial: WorldState

    def at(self, t: float) -> FrameSpec:
        for k, a in enumerate(self.actions):
            if a.t0 <= t <= a.t1:
                i, j, w = a.index(t)
                pos = (1 - w) * a.pos[i] + w * a.pos[j]
                quat = slerp(a.quat[i], a.quat[j], w)
                fingers = (1 - w) * a.fingers[i] + w * a.fingers[j]
                state = a.states[j] if w >= 0.5 else a.states[i]
                return FrameSpec(pos, quat, fingers, state, a.focus, k, float(k))
        last = len(self.actions) - 1
        for k, g in enumerate(self.gaps):
            if g.t0 <= t <= g.t1:
                return _gap_at(g, t, k - 1, last)
        return _gap_at(self.gaps[-1], self.gaps[-1].t1, len(self.gaps) - 2, last)


def _gap_at(g: _Gap, t: float, before: int = 0, last: int = 0) -> FrameSpec:
    """Hand path in a gap: out to the rest pose and back (long gaps) or straight across, then a hold.

    The hand arrives at the next action's ready pose at 80% of the gap and holds still,
    so the labelled segment (whose first EPIC frame may show a time up to 2 frames
    early) starts on a settled hand, as annotators mark real actions.
    """
    tau = (t - g.t0) / max(g.t1 - g.t0, 1e-9)
    w_focus = float(min_jerk((tau - 0.15) / 0.6))
    focus = g.focus0 + w_focus * (g.focus1 - g.focus0)
    slot = float(np.clip(before + w_focus, 0.0, last))  # the head moves to the next viewpoint as it looks there
    if g.rest is None:
        w = float(min_jerk(tau / 0.8))
        pos = g.start[0] + w * (g.end[0] - g.start[0])
        quat = slerp(g.start[1], g.end[1], w)
    elif tau < 0.35:
        w = float(min_jerk(tau / 0.35))
        pos = g.start[0] + w * (g.rest[0] - g.start[0])
        quat = slerp(g.start[1], g.rest[1], w)
    elif tau < 0.42:
        pos, quat = g.rest
    else:
        w = float(min_jerk((tau - 0.42) / 0.38))
        pos = g.rest[0] + w * (g.end[0] - g.rest[0])
        quat = slerp(g.rest[1], g.end[1], w)
    return FrameSpec(
        np.asarray(pos, float), np.asarray(quat, float), _RELAXED.copy(), g.state, focus, -1, slot
    )


def _rest(
    focus: np.ndarray, side: str, front_y: float, counter_h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rest pose below the counter's front edge, beside the body (out of an egocentric view)."""
    dx = 0.18 if side == "right" else -0.18
    pos = np.array([focus[0] + dx, front_y - 0.16, counter_h - 0.28])
    r = hand_rotation(np.array([0.0, 0.3, -1.0]), np.array([-dx, 0.0, 0.0]), side)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, r.ravel())
    return pos, q


def build_timeline(
    kit: Kitchen,
    data: mujoco.MjData,
    tasks: list[str],
    side: str,
    rng: np.random.Generator,
    lead_in: tuple[float, float] = (1.1, 1.6),
    gap: tuple[float, float] = (0.7, 1.9),
    tail: float = 0.8,
    free_motion: str = "sideways",
) -> Timeline:
    """Script ``tasks`` in order from the state in ``data``; gaps of ``gap`` seconds (uniform) between them."""
    scratch = mujoco.MjData(kit.model)
    st = WorldState.from_data(kit, data)
    initial = st.copy()
    front_y = -kit.layout.counter_half[1]
    h = kit.layout.counter_height
    t = float(rng.uniform(*lead_in))
    actions: list[Action] = []
    gaps: list[_Gap] = []
    gaps_start = 0.0
    prev_end: tuple[np.ndarray, np.ndarray] | None = None
    prev_focus: np.ndarray | None = None
    for k, tid in enumerate(tasks):
        action, after = build_action(kit, scratch, st, get_task(tid), side, rng, t, free_motion)
        start = (action.pos[0], action.quat[0])
        focus1 = action.focus
        if prev_end is None:
            rest = _rest(focus1, side, front_y, h)
            gaps.append(_Gap(0.0, t, rest, start, rest, focus1, focus1, st))
        else:
            g0 = gaps_start
            long_gap = (t - g0) >= 1.1
            mid_focus = 0.5 * (prev_focus + focus1) if prev_focus is not None else focus1
            rest = _rest(mid_focus, side, front_y, h) if long_gap else None
            gaps.append(_Gap(g0, t, prev_end, start, rest, prev_focus, focus1, st))
        actions.append(action)
        st = after
        prev_end = (action.pos[-1], action.quat[-1])
        prev_focus = focus1
        gaps_start = action.t1
        t = action.t1 + (float(rng.uniform(*gap)) if k + 1 < len(tasks) else tail)
    if prev_end is None:
        raise ValueError("timeline.py: a video needs at least one task")
    rest = _rest(prev_focus, side, front_y, h)
    gaps.append(_Gap(gaps_start, t, prev_end, rest, rest, prev_focus, prev_focus, st))
    return Timeline(actions=actions, gaps=gaps, duration=t, initial=initial)
