"""A human hand with forearm (gymnasium-robotics' Adroit hand), posed kinematically, read as FrankMocap's 21 joints.

The Adroit model (Apache-2.0, Vikash Kumar) ships with gymnasium-robotics: a
skin-coloured five-finger right hand on a forearm. :func:`hand_spec` loads it
into a fresh ``MjSpec`` (the base of a scene: kitchens add to it) with a free
joint on the forearm, and mirrors it for a left hand.

**OpenPose joints, in one place** (:data:`OPENPOSE_SOURCES`): 0 wrist (the
``palm`` body origin, where the wrist's second axis sits); thumb 1–4 =
``thbase`` (CMC), ``thhub`` (MCP), ``thdistal`` (IP), ``S_thtip``; for index
(``ff``), middle (``mf``), ring (``rf``) and little (``lf``) fingers the
``<f>knuckle`` (MCP), ``<f>middle`` (PIP), ``<f>distal`` (DIP) body origins and
the ``S_<f>tip`` site. Palm centre = mean of joints 0, 5, 9, 13, 17 (docs/formats.md).

**Hand frame** (what FrankMocap's global hand rotation means). The canonical,
zero-rotation right hand follows MANO's template as we understand it: fingers
along ``−x``, thumb side ``+y``, palm normal (out of the palm) ``+z`` — i.e.
``n = t × f`` for a right hand. (The MANO files are not shipped here, so this
is our reading of the template, not a check against it.) The left hand is the
mirror image ``M = diag(−1, 1, 1)``: its canonical frame is ``M R M`` of the
right's, as FrankMocap's un-mirroring implies (x of joints and the y/z
axis-angle components flip). In the Adroit palm body, fingers point ``+z``,
the thumb sits at ``+x`` and the palm faces ``−y``; :data:`R_PALM_CANON`
holds the canonical axes in those coordinates.

The hand is posed kinematically: :class:`HandPoser` puts the *palm frame*
(origin at the palm centre, axes the canonical hand frame) at a world pose and
sets the fingers; the caller then runs ``mj_kinematics``/``mj_forward``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from palmcast.world.objects import WorldError

__all__ = [
    "FINGER_JOINTS",
    "GRIPS",
    "HAND_GEOM_GROUP",
    "HAND_SIDES",
    "MIRROR",
    "OPENPOSE_JOINTS",
    "OPENPOSE_SOURCES",
    "PALM_JOINTS",
    "R_PALM_CANON",
    "HandError",
    "HandInfo",
    "HandPoser",
    "adroit_dir",
    "hand_spec",
]

HandSide = Literal["right", "left"]
HAND_SIDES: tuple[str, ...] = ("right", "left")
HAND_GEOM_GROUP = 2  # the hand's visual geoms; hide this group for hand-free renders
MIRROR = np.diag([-1.0, 1.0, 1.0])

OPENPOSE_JOINTS: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)  # fmt: skip
# (element type, Adroit name) per OpenPose joint
OPENPOSE_SOURCES: tuple[tuple[str, str], ...] = (
    ("body", "palm"),
    ("body", "thbase"), ("body", "thhub"), ("body", "thdistal"), ("site", "S_thtip"),
    ("body", "ffknuckle"), ("body", "ffmiddle"), ("body", "ffdistal"), ("site", "S_fftip"),
    ("body", "mfknuckle"), ("body", "mfmiddle"), ("body", "mfdistal"), ("site", "S_mftip"),
    ("body", "rfknuckle"), ("body", "rfmiddle"), ("body", "rfdistal"), ("site", "S_rftip"),
    ("body", "lfknuckle"), ("body", "lfmiddle"), ("body", "lfdistal"), ("site", "S_lftip"),
)  # fmt: skip
PALM_JOINTS: tuple[int, ...] = (0, 5, 9, 13, 17)

# Canonical hand axes (columns: x = −fingers, y = thumb side, z = palm normal) in palm-body coordinates.
R_PALM_CANON = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])

FINGER_JOINTS: tuple[str, ...] = (
    "FFJ3", "FFJ2", "FFJ1", "FFJ0", "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip


def _grip(
    flex: tuple[float, float, float],
    thumb: tuple[float, float, float, float, float],
    spread: float = 0.0,
) -> dict[str, float]:
    out: dict[str, float] = {}
    for f, s in (("FF", -spread), ("MF", 0.0), ("RF", spread * 0.5), ("LF", spread)):
        out[f"{f}J3"] = s
        out[f"{f}J2"], out[f"{f}J1"], out[f"{f}J0"] = flex
    out["LFJ4"] = 0.0  # kept fixed: joint 17 (little MCP) must not move relative to the palm
    for k, v in zip(("THJ4", "THJ3", "THJ2", "THJ1", "THJ0"), thumb, strict=True):
        out[k] = v
    return out


# Named finger configurations (Adroit joint values, rad); scripts blend between them.
GRIPS: dict[str, dict[str, float]] = {
    "relaxed": _grip((0.25, 0.30, 0.20), (0.3, 0.3, 0.0, 0.0, -0.2), 0.05),
    "open": _grip((0.05, 0.05, 0.05), (0.6, 0.2, 0.0, 0.0, 0.0), 0.12),
    "flat": _grip((0.0, 0.0, 0.0), (0.2, 0.1, 0.0, 0.2, 0.0), 0.0),
    "hook": _grip((1.05, 1.10, 0.80), (0.5, 0.9, 0.1, 0.3, -0.6), 0.0),
    "pinch": _grip((0.70, 0.80, 0.50), (0.9, 1.1, 0.1, 0.3, -0.5), 0.05),
}


class HandError(WorldError, ValueError):
    """A hand side, grip or model given to the hand module is invalid."""


@dataclass(frozen=True)
class HandInfo:
    """Names in a spec built by :func:`hand_spec`."""

    side: str
    root_joint: str = "hand_root"
    root_body: str = "forearm"
    material: str = "MatViz"


def adroit_dir() -> str:
    """Directory of the Adroit hand assets inside the installed gymnasium-robotics."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise HandError(
            "human_hand.py: gymnasium-robotics is not installed; it ships the Adroit hand"
        )
    d = os.path.join(os.path.dirname(spec.origin), "envs", "assets", "adroit_hand")
    if not os.path.isfile(os.path.join(d, "adroit_model.xml")):
        raise HandError(f"human_hand.py: no adroit_model.xml under {d}")
    return d


def hand_spec(
    side: str = "right", skin_rgba: tuple[float, float, float, float] | None = None
) -> tuple[mujoco.MjSpec, HandInfo]:
    """A new ``MjSpec`` holding only the hand with forearm (free joint ``hand_root``), right or left.

    The hand's visual geoms go to geom group :data:`HAND_GEOM_GROUP`, its collision
    geoms stop colliding (the hand is posed kinematically), and the Adroit file's
    costly visual defaults (shadow size 4096, 8 samples) are reset.
    """
    if side not in HAND_SIDES:
        raise HandError(f"human_hand.py: hand side {side!r}; valid: right, left")
    d = adroit_dir()
    xml = f"""<mujoco model="palmcast_hand_{side}">
  <include file="{d}/adroit_assets.xml"/>
  <compiler angle="radian" meshdir="{d}/resources/meshes" texturedir="{d}/resources/textures"/>
  <worldbody>
    <body name="forearm">
      <freejoint name="hand_root"/>
      <inertial pos="0 0 0.2" mass="1.5" diaginertia="0.01 0.01 0.005"/>
      <geom name="V_forearm" class="D_Vizual" pos="0 -.01 .181" euler="0 0 -1.57" mesh="forearm_simple"/>
      <geom name="V_upperarm" class="D_Vizual" type="capsule" fromto="0 -.01 .06 0 -.01 -.5" size="0.045" material="MatViz"/>
      <include file="{d}/adroit_model.xml"/>
    </body>
  </worldbody>
</mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    for g in spec.geoms:
        if g.contype or g.conaffinity or g.group == 4:
            g.contype = 0
            g.conaffinity = 0
        if g.group == 1:
            g.group = HAND_GEOM_GROUP
    for p in list(spec.pairs):
        spec.delete(p)
    # the Adroit asset file brings scene textures (wood, marble, ...) the hand never uses:
    # drop them, they cost time in every renderer's context upload
    for m in list(spec.materials):
        if m.name not in ("MatViz", "MatColl"):
            spec.delete(m)
    for t in list(spec.textures):
        spec.delete(t)
    if skin_rgba is not None:
        spec.material("MatViz").rgba = list(skin_rgba)
    spec.material("MatViz").reflectance = 0.0
    if side == "left":
        _mirror(spec)
    return spec, HandInfo(side=side)


def _mirror(spec: mujoco.MjSpec) -> None:
    """Mirror the hand in x (every local frame): ``p → M p``, ``q → (w, x, −y, −z)``, hinge axis ``a → −M a``."""

    def mq(q: np.ndarray) -> list[float]:
        return [q[0], q[1], -q[2], -q[3]]

    def mp(p: np.ndarray) -> list[float]:
        return [-p[0], p[1], p[2]]

    for mesh in spec.meshes:
        mesh.scale = [-mesh.scale[0], mesh.scale[1], mesh.scale[2]]
    root = spec.body("forearm")

    def walk(body: mujoco.MjsBody, is_root: bool) -> None:
        if not is_root:
            body.pos, body.quat = mp(body.pos), mq(body.quat)
        body.ipos, body.iquat = mp(body.ipos), mq(body.iquat)
        for g in body.geoms:
            g.pos, g.quat = mp(g.pos), mq(g.quat)
        for s in body.sites:
            s.pos, s.quat = mp(s.pos), mq(s.quat)
        for j in body.joints:
            if j.type == mujoco.mjtJoint.mjJNT_HINGE:
                j.pos, j.axis = mp(j.pos), [j.axis[0], -j.axis[1], -j.axis[2]]
        for c in body.bodies:
            walk(c, False)

    walk(root, True)


class HandPoser:
    """Poses the hand of a compiled model: palm frame at a world pose, fingers from a grip blend.

    ``palm frame``: origin = palm centre (mean of OpenPose joints 0, 5, 9, 13, 17),
    rotation = the canonical hand frame (module docstring), so FrankMocap's global
    rotation in a camera is ``R_cam_world · R_world_palmframe``.
    """

    def __init__(self, model: mujoco.MjModel, info: HandInfo) -> None:
        self.model = model
        self.info = info
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, info.root_joint)
        if jid < 0:
            raise HandError(
                f"human_hand.py: joint {info.root_joint!r} not in the model; build it with hand_spec()"
            )
        self.root_qpos = int(model.jnt_qposadr[jid])
        self.finger_qpos = {}
        for name in FINGER_JOINTS + ("WRJ0", "WRJ1"):
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise HandError(f"human_hand.py: finger joint {name!r} missing from the model")
            self.finger_qpos[name] = int(model.jnt_qposadr[j])
        self.sources: list[tuple[bool, int]] = []
        for kind, name in OPENPOSE_SOURCES:
            obj = mujoco.mjtObj.mjOBJ_BODY if kind == "body" else mujoco.mjtObj.mjOBJ_SITE
            self.sources.append((kind == "body", mujoco.mj_name2id(model, obj, name)))
        self.palm_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "palm")
        self.r_palm_canon = R_PALM_CANON if info.side == "right" else MIRROR @ R_PALM_CANON @ MIRROR
        # fixed transform forearm root -> palm frame, measured at the identity root pose
        data = mujoco.MjData(model)
        data.qpos[self.root_qpos : self.root_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
        self.set_fingers(data, GRIPS["relaxed"])
        mujoco.mj_kinematics(model, data)
        p, r = self.palm_frame(data)
        self.palm_in_root = (p, r)  # root = identity, so these are the offset

    def set_fingers(self, data: mujoco.MjData, values: dict[str, float]) -> None:
        """Set finger joints (Adroit names -> rad); the wrist stays straight (WRJ0 = WRJ1 = 0)."""
        for name, v in values.items():
            if name not in self.finger_qpos:
                raise HandError(
                    f"human_hand.py: unknown finger joint {name!r}; valid: {', '.join(FINGER_JOINTS)}"
                )
            data.qpos[self.finger_qpos[name]] = v
        data.qpos[self.finger_qpos["WRJ0"]] = 0.0
        data.qpos[self.finger_qpos["WRJ1"]] = 0.0

    def set_pose(
        self,
        data: mujoco.MjData,
        palm_pos: np.ndarray,
        palm_rot: np.ndarray,
        fingers: dict[str, float],
    ) -> None:
        """Place the palm frame at ``palm_pos`` (3,) with rotation ``palm_rot`` (3, 3) in world coordinates.

        ``T_world_root = T_world_palm · T_root_palm⁻¹``.
        """
        p_off, r_off = self.palm_in_root
        r_root = np.asarray(palm_rot, float) @ r_off.T
        t_root = np.asarray(palm_pos, float) - r_root @ p_off
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, r_root.ravel())
        data.qpos[self.root_qpos : self.root_qpos + 3] = t_root
        data.qpos[self.root_qpos + 3 : self.root_qpos + 7] = quat
        self.set_fingers(data, fingers)

    def joints21(self, data: mujoco.MjData) -> np.ndarray:
        """The 21 OpenPose joints in world coordinates, (21, 3), after kinematics."""
        out = np.empty((21, 3))
        for k, (is_body, i) in enumerate(self.sources):
            out[k] = data.xpos[i] if is_body else data.site_xpos[i]
        return out

    def palm_frame(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """``(palm centre (3,), canonical hand rotation (3, 3))`` in world coordinates."""
        j = self.joints21(data)
        centre = j[list(PALM_JOINTS)].mean(axis=0)
        r = data.xmat[self.palm_body].reshape(3, 3) @ self.r_palm_canon
        return centre, r


def blend_grips(a: str, b: str, w: float) -> dict[str, float]:
    """Finger values ``(1 − w)·a + w·b`` between two named grips (``w`` clipped to [0, 1])."""
    for g in (a, b):
        if g not in GRIPS:
            raise HandError(f"human_hand.py: unknown grip {g!r}; valid: {', '.join(GRIPS)}")
    w = float(np.clip(w, 0.0, 1.0))
    return {k: (1 - w) * GRIPS[a][k] + w * GRIPS[b][k] for k in GRIPS[a]}


def finger_pose_mano(fingers: dict[str, float], side: str) -> np.ndarray:
    """An approximate MANO finger pose (45,) from Adroit finger values, for ``pred_hand_pose[:, 3:]``.

    MANO's 15 joints in its order (index, middle, little, ring, thumb; 3 each), each
    an axis-angle flexion about the canonical ``+y`` axis (``−y`` for the thumb's
    last two), mirrored (y, z components negated) for the left hand.
    """
    order = [
        ("FF", "J2", "J1", "J0"),
        ("MF", "J2", "J1", "J0"),
        ("LF", "J2", "J1", "J0"),
        ("RF", "J2", "J1", "J0"),
    ]
    vals: list[np.ndarray] = []
    for f, *js in order:
        for j in js:
            vals.append(np.array([0.0, fingers[f + j], 0.0]))
    for j in ("THJ3", "THJ1", "THJ0"):
        vals.append(np.array([0.0, 0.0, fingers[j]]))
    out = np.concatenate(vals)
    if side == "left":
        out = out.reshape(15, 3) * np.array([1.0, -1.0, -1.0])
        out = out.ravel()
    return out


__all__ += ["blend_grips", "finger_pose_mano"]


def hand_rotation(finger_dir: np.ndarray, palm_normal: np.ndarray, side: str) -> np.ndarray:
    """The canonical hand rotation (3, 3) whose fingers point along ``finger_dir`` and palm faces ``palm_normal``.

    Right hand: ``x = −f``, ``z = n``; left hand: ``x = +f``, ``z = n`` (its mirrored
    template); ``y = z × x``. ``palm_normal`` is made orthogonal to ``finger_dir``.
    """
    f = np.asarray(finger_dir, float)
    f = f / np.linalg.norm(f)
    n = np.asarray(palm_normal, float)
    n = n - np.dot(n, f) * f
    nn = np.linalg.norm(n)
    if nn < 1e-9:
        raise HandError("human_hand.py: palm normal is parallel to the finger direction")
    z = n / nn
    x = -f if side == "right" else f
    return np.stack([x, np.cross(z, x), z], axis=1)


__all__ += ["hand_rotation"]
