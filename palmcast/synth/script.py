"""Scripted hand actions: approach, grasp, manipulate, release, withdraw — and the object really moves.

Everything is kinematic and deterministic given the generator: an :class:`Action`
holds dense samples (every ``1/SAMPLE_HZ`` s) of the palm frame (position and
canonical hand rotation, ``palmcast.world.human_hand``), the finger joints and
the object's state, which :class:`palmcast.synth.timeline.Timeline`
interpolates at the video's frame times.

Phases of an action of duration ``D`` (fractions jittered per action):
``[0, a1)`` ready → pre-contact, ``[a1, a2)`` pre-contact → contact while the
fingers close, ``[a2, a3)`` manipulation — the palm rides on the part's handle
frame, ``palm(u) = F(u) · F(0)⁻¹ · palm(0)``, while the object state follows a
minimum-jerk profile ``u = 10τ³ − 15τ⁴ + 6τ⁵`` — and ``[a3, 1]`` release and
withdraw. The object state changes only during ``[a2, a3)``, strictly inside
the labelled segment.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from palmcast.synth.errors import SynthError
from palmcast.synth.vocabulary import Task
from palmcast.world import objects as ob
from palmcast.world.human_hand import FINGER_JOINTS, GRIPS, hand_rotation
from palmcast.world.kitchen import Kitchen

__all__ = [
    "SAMPLE_HZ",
    "Action",
    "WorldState",
    "apply_world_state",
    "build_action",
    "feasible",
    "min_jerk",
    "slerp",
]

SAMPLE_HZ = 60.0
UP = np.array([0.0, 0.0, 1.0])
TOWARD_PERSON = np.array([0.0, -1.0, 0.0])


@dataclass
class WorldState:
    """Kinematic object state: articulation values ``joints[(kind, role)]`` and free-body poses ``poses[(kind, body)]`` (7,)."""

    joints: dict[tuple[str, str], float] = field(default_factory=dict)
    poses: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)

    def copy(self) -> WorldState:
        return WorldState(dict(self.joints), {k: v.copy() for k, v in self.poses.items()})

    @classmethod
    def from_data(cls, kit: Kitchen, data: mujoco.MjData) -> WorldState:
        st = cls()
        for kind, info in kit.objects.items():
            s = ob.read_state(kit.model, data, info)
            for role, v in s.joints.items():
                st.joints[(kind, role)] = v
            for role, p in s.poses.items():
                st.poses[(kind, role)] = p.copy()
        return st


def apply_world_state(kit: Kitchen, data: mujoco.MjData, st: WorldState) -> None:
    """Write ``st`` into ``data.qpos`` (joints by role; free bodies' root qpos = pose). Run kinematics after."""
    by_kind: dict[str, dict[str, float]] = {}
    for (kind, role), v in st.joints.items():
        by_kind.setdefault(kind, {})[role] = v
    for kind, vals in by_kind.items():
        ob.apply_state(kit.model, data, kit.objects[kind], vals)
    for (kind, body), pose in st.poses.items():
        info = kit.objects[kind]
        jid = mujoco.mj_name2id(kit.model, mujoco.mjtObj.mjOBJ_JOINT, _free_joint_name(info, body))
        adr = kit.model.jnt_qposadr[jid]
        data.qpos[adr : adr + 7] = pose


def _free_joint_name(info: ob.ObjectInfo, body: str) -> str:
    role = "free" if body == "bowl" else body
    return info.joints[role]


def min_jerk(tau: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk progress ``10τ³ − 15τ⁴ + 6τ⁵`` for ``τ`` clipped to [0, 1]."""
    t = np.clip(np.asarray(tau, float), 0.0, 1.0)
    return t**3 * (10 - 15 * t + 6 * t * t)


def _quat(r: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(r, float).ravel())
    return q


def _mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)


def slerp(q0: np.ndarray, q1: np.ndarray, w: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (shortest path)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + w * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - w) * th) * q0 + np.sin(w * th) * q1) / np.sin(th)


def _fingers(name: str) -> np.ndarray:
    return np.array([GRIPS[name][j] for j in FINGER_JOINTS])


@dataclass
class Action:
    """One scripted action: dense samples over ``[t0, t0 + duration]`` (video seconds).

    ``pos`` (S, 3), ``quat`` (S, 4) palm frame; ``fingers`` (S, 22) in ``FINGER_JOINTS``
    order; ``states`` S world states; ``manip`` the (start, end) video times of the
    manipulation phase; ``focus`` the point the person looks at.
    """

    task: Task
    t0: float
    duration: float
    pos: np.ndarray
    quat: np.ndarray
    fingers: np.ndarray
    states: list[WorldState]
    manip: tuple[float, float]
    focus: np.ndarray
    state_before: dict[str, float]
    state_after: dict[str, float]

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def index(self, t: float) -> tuple[int, int, float]:
        """Samples ``i, j`` around video time ``t`` and the weight of ``j``."""
        x = (t - self.t0) * SAMPLE_HZ
        n = len(self.pos)
        x = float(np.clip(x, 0, n - 1))
        i = int(np.floor(x))
        j = min(i + 1, n - 1)
        return i, j, x - i


def feasible(task: Task, st: WorldState, kit: Kitchen) -> bool:
    """Whether ``task`` makes sense from ``st``: open only what is closed, close only what is open."""
    if task.kind not in kit.objects:
        return False
    if task.part is None:
        return True
    v = st.joints[(task.kind, task.part)]
    hi = kit.objects[task.kind].joint_ranges[task.part][1]
    return v < 0.1 * hi if task.opens else v > 0.45 * hi


def _site(
    kit: Kitchen, scratch: mujoco.MjData, st: WorldState, kind: str, role: str
) -> tuple[np.ndarray, np.ndarray]:
    apply_world_state(kit, scratch, st)
    mujoco.mj_kinematics(kit.model, scratch)
    return ob.site_frame(kit.model, scratch, kit.objects[kind], role)


def build_action(
    kit: Kitchen,
    scratch: mujoco.MjData,
    st: WorldState,
    task: Task,
    side: str,
    rng: np.random.Generator,
    t0: float,
) -> tuple[Action, WorldState]:
    """Script ``task`` starting at video time ``t0`` from state ``st``; returns the action and the state after it."""
    if not feasible(task, st, kit):
        raise SynthError(
            f"script.py: task {task.id} is not feasible from the current state {st.joints}"
        )
    info = kit.objects[task.kind]
    duration = float(rng.uniform(2.3, 3.0))
    a1 = float(rng.uniform(0.22, 0.30))
    a2 = a1 + float(rng.uniform(0.08, 0.12))
    a3 = float(rng.uniform(0.76, 0.82))
    n = int(np.floor(duration * SAMPLE_HZ)) + 1
    ts = np.arange(n) / SAMPLE_HZ  # (S,) seconds since t0
    frame_at, state_at, grip, pose0, back = _manipulation(kit, scratch, st, task, info, side, rng)
    u_end = 1.0
    # contact pose in the moving frame
    f0p, f0r = frame_at(0.0)
    off_p = f0r.T @ (pose0[0] - f0p)
    off_r = f0r.T @ pose0[1]

    def palm_at(u: float) -> tuple[np.ndarray, np.ndarray]:
        fp, fr = frame_at(u)
        return fp + fr @ off_p, fr @ off_r

    c_end_p, c_end_r = palm_at(u_end)
    lateral = rng.uniform(-0.04, 0.04)
    ready_p = pose0[0] + 0.14 * TOWARD_PERSON + 0.06 * UP + np.array([lateral, 0.0, 0.0])
    pre_p = pose0[0] + 0.06 * back
    post_p = c_end_p + 0.06 * back
    done_p = (
        c_end_p + 0.08 * TOWARD_PERSON + 0.04 * UP + np.array([rng.uniform(-0.04, 0.04), 0.0, 0.0])
    )
    tilt = _small_rotation(rng, 0.25)
    # curved approach and withdrawal: a bump of a few cm, peaking mid-way (path variation)
    arc_in = rng.normal(0.0, 0.015, 3) + 0.02 * UP
    arc_out = rng.normal(0.0, 0.015, 3) + 0.015 * UP
    ready_q, contact_q, end_q = _quat(tilt @ pose0[1]), _quat(pose0[1]), _quat(c_end_r)
    done_q = _quat(_small_rotation(rng, 0.25) @ c_end_r)
    relaxed, open_, closed = _fingers("relaxed"), _fingers("open"), _fingers(grip)
    pos = np.empty((n, 3))
    quat = np.empty((n, 4))
    fingers = np.empty((n, len(FINGER_JOINTS)))
    states: list[WorldState] = []
    for k, t in enumerate(ts):
        tau = t / duration
        if tau < a1:
            w = float(min_jerk(tau / a1))
            pos[k] = ready_p + w * (pre_p - ready_p) + np.sin(np.pi * w) * arc_in
            quat[k] = slerp(ready_q, contact_q, w)
            fingers[k] = relaxed + w * (open_ - relaxed)
            states.append(st)
        elif tau < a2:
            w = float(min_jerk((tau - a1) / (a2 - a1)))
            pos[k] = pre_p + w * (pose0[0] - pre_p)
            quat[k] = contact_q
            fingers[k] = open_ + w * (closed - open_)
            states.append(st)
        elif tau < a3:
            u = float(min_jerk((tau - a2) / (a3 - a2)))
            p, r = palm_at(u)
            pos[k], quat[k] = p, _quat(r)
            fingers[k] = closed
            states.append(state_at(u))
        else:
            w = (tau - a3) / (1.0 - a3)
            final = state_at(u_end)
            if w < 0.35:
                v = float(min_jerk(w / 0.35))
                pos[k] = c_end_p + v * (post_p - c_end_p)
                quat[k] = end_q
                fingers[k] = closed + v * (open_ - closed)
            else:
                v = float(min_jerk((w - 0.35) / 0.65))
                pos[k] = post_p + v * (done_p - post_p) + np.sin(np.pi * v) * arc_out
                quat[k] = slerp(end_q, done_q, v)
                fingers[k] = open_ + v * (relaxed - open_)
            states.append(final)
    after = state_at(u_end)
    action = Action(
        task=task,
        t0=t0,
        duration=duration,
        pos=pos,
        quat=quat,
        fingers=fingers,
        states=states,
        manip=(t0 + a2 * duration, t0 + a3 * duration),
        focus=pose0[0] - 0.03 * UP,
        state_before=_summary(task, st),
        state_after=_summary(task, after),
    )
    return action, after


def _summary(task: Task, st: WorldState) -> dict[str, float]:
    """The task-relevant state as flat named values (for the truth's action table)."""
    if task.part is not None:
        return {f"{task.kind}/{task.part}": float(st.joints[(task.kind, task.part)])}
    out: dict[str, float] = {}
    for (kind, body), p in sorted(st.poses.items()):
        if kind == task.kind:
            out[f"{kind}/{body}/x"], out[f"{kind}/{body}/y"], out[f"{kind}/{body}/z"] = (
                float(v) for v in p[:3]
            )
    return out


def _small_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    ang = float(rng.uniform(-max_angle, max_angle))
    q = np.array([np.cos(ang / 2), *(np.sin(ang / 2) * axis)])
    return _mat(q)


def _manipulation(kit, scratch, st, task, info, side, rng):  # noqa: ANN001, ANN202
    """``(frame_at(u), state_at(u), grip, (palm_pos0, palm_rot0), back_dir)`` for a task.

    ``frame_at`` gives the moving handle frame (position, rotation) at progress u;
    the palm's contact pose is chosen in world terms from the frame at u = 0.
    """
    kind = task.kind
    if task.part is not None:
        lo, hi = info.joint_ranges[task.part]
        s0 = st.joints[(kind, task.part)]
        s1 = (
            float(rng.uniform(0.6, 0.95)) * hi
            if task.opens
            else lo + float(rng.uniform(0.0, 0.03)) * hi
        )
        site_role = {"drawers": f"{task.part}_handle"}.get(kind, "handle")

        def state_at(u: float) -> WorldState:
            s = st.copy()
            s.joints[(kind, task.part)] = s0 + (s1 - s0) * u
            return s

        def frame_at(u: float) -> tuple[np.ndarray, np.ndarray]:
            return _site(kit, scratch, state_at(u), kind, site_role)

        p, r = frame_at(0.0)
        sx, sy, sz = r[:, 0], r[:, 1], r[:, 2]
        knob = getattr(getattr(info.params, "handle", None), "shape", "bar") == "knob"
        if kind == "door" and task.opens:
            n = sy if side == "right" else -sy
            f = -sz
            pos = p - 0.025 * n + 0.02 * sz
            return (
                frame_at,
                state_at,
                "pinch" if knob else "hook",
                (pos, hand_rotation(f, n, side)),
                -f,
            )
        if not task.opens and kind in ("door", "drawers"):
            # fingertips push the front: palm down, fingers level into the face, forearm level
            f = -sz - 0.1 * UP
            f = f / np.linalg.norm(f)
            pos = p + 0.10 * sz + 0.035 * UP + 0.02 * (sx if kind == "drawers" else sy)
            return frame_at, state_at, "flat", (pos, hand_rotation(f, -UP, side)), -f
        # drawers open, toaster open/close: hook over the handle from above, forearm nearly level
        f = -sz - 0.25 * sy
        f = f / np.linalg.norm(f)
        n = -sy
        pos = p + 0.03 * sy + 0.035 * sz
        return frame_at, state_at, "pinch" if knob else "hook", (pos, hand_rotation(f, n, side)), -f
    if kind == "bowl":
        pose0 = st.poses[(kind, "bowl")].copy()
        ang = float(rng.choice([0.0, np.pi])) + float(rng.uniform(-0.5, 0.5))
        dist = float(rng.uniform(0.12, 0.22))
        d = dist * np.array([np.cos(ang), 0.4 * np.sin(ang), 0.0])
        dyaw = float(rng.uniform(-0.4, 0.4))

        def state_at(u: float) -> WorldState:
            s = st.copy()
            pose = pose0.copy()
            pose[:3] = pose0[:3] + d * u + UP * 0.04 * np.sin(np.pi * u)
            q = np.array([np.cos(dyaw * u / 2), 0.0, 0.0, np.sin(dyaw * u / 2)])
            res = np.zeros(4)
            mujoco.mju_mulQuat(res, q, pose0[3:])
            pose[3:] = res
            s.poses[(kind, "bowl")] = pose
            return s

        def frame_at(u: float) -> tuple[np.ndarray, np.ndarray]:
            return _site(kit, scratch, state_at(u), kind, "grasp")

        p, r = frame_at(0.0)
        sy, sz = r[:, 1], r[:, 2]
        f = -sz - 0.45 * sy
        f = f / np.linalg.norm(f)
        n = -sy
        pos = p + 0.035 * sy + 0.03 * sz
        return frame_at, state_at, "pinch", (pos, hand_rotation(f, n, side)), -f
    if kind == "veggies":
        pieces = [b for b in info.free_bodies]
        p0 = np.array([st.poses[(kind, b)][:3] for b in pieces])  # (P, 3)
        centre = p0.mean(axis=0)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        dvec = np.array([sign, float(rng.uniform(-0.3, 0.3)), 0.0])
        dvec /= np.linalg.norm(dvec)
        dist = float(rng.uniform(0.08, 0.14))
        start = centre - dvec * 0.07
        start[2] = float(p0[:, 2].max()) + 0.045
        proj = (p0 - start) @ dvec  # (P,) distance ahead of the sweep start
        moved = rng.random(len(pieces)) < 0.8
        moved[int(np.argmin(proj))] = True
        u_hit = np.clip((proj - 0.04) / dist, 0.0, 0.7)
        gain = rng.uniform(0.75, 1.0, len(pieces))

        def state_at(u: float) -> WorldState:
            s = st.copy()
            for i, b in enumerate(pieces):
                if moved[i]:
                    v = np.clip((u - u_hit[i]) / (1.0 - u_hit[i]), 0.0, 1.0)
                    pose = s.poses[(kind, b)].copy()
                    pose[:3] = p0[i] + dvec * dist * gain[i] * v
                    s.poses[(kind, b)] = pose
            return s

        sz = -dvec
        sx = np.cross(UP, sz)
        r_frame = np.stack([sx, UP, sz], axis=1)

        def frame_at(u: float) -> tuple[np.ndarray, np.ndarray]:
            return start + dvec * dist * u, r_frame

        f = np.array([0.0, 1.0, 0.0]) - 0.45 * UP  # fingers forward and down, palm facing the sweep
        return frame_at, state_at, "flat", (start.copy(), hand_rotation(f, dvec, side)), -dvec
    raise SynthError(f"script.py: no script for object kind {kind!r}")
