"""The Panda's model: builds the MJCF/MjSpec of the Franka Panda, the table and the spatula.

One job: model assembly. The scene around it (layouts, the cached compiled scenes,
``RobotScene``) is ``palmcast.world.robot``'s, which re-exports the public names here.

Composed with ``MjSpec`` from files a pip package installs (gymnasium-robotics'
``kitchen_franka`` Panda: arm, hand, meshes; Apache-2.0): nothing is downloaded.

**Robot.** Joints ``panda/joint1..7``, fingers ``panda/finger_l``/``finger_r``
(the kitchen model's names, renamed), position actuators on every joint,
gravity compensation on every link (as the real Panda's controller does). The
paper's Robotiq 2F gripper is replaced by the Panda hand. A **TCP** site
``panda/tcp`` sits midway between the finger pads, 0.225 m along link 7's axis
(the model's own ``end_effector`` site, 0.21 m, is at the pads' upper edge):
site ``z`` is the approach direction, ``y`` the axis the fingers close along.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import re
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from palmcast.world.robot import SceneParams

__all__ = [
    "SPATULA_HALF_THICKNESS",
    "SPATULA_REACH",
    "TCP_OFFSET",
    "panda_kinematics_model",
]


TCP_OFFSET: float = 0.225  # m along link 7's z axis
SPATULA_HALF_THICKNESS: float = 0.01  # handle half-size along the closing axis
SPATULA_REACH: float = 0.14  # blade's lower edge, along TCP z from the TCP (m)


# ---------------------------------------------------------------------------------------------
# The Panda


def _franka_dir() -> str:
    """The kitchen Panda's files, located without importing gymnasium_robotics (slow, noisy)."""
    found = importlib.util.find_spec("gymnasium_robotics")
    roots = list(found.submodule_search_locations or []) if found else []
    for root in roots:
        d = os.path.join(root, "envs", "assets", "kitchen_franka", "franka_assets")
        if os.path.isfile(os.path.join(d, "chain.xml")):
            return d
    from palmcast.world.robot import RobotWorldError  # robot.py imports this module

    raise RobotWorldError(
        "robot.py: Franka model files (gymnasium_robotics/envs/assets/kitchen_franka) not found; "
        "install gymnasium-robotics"
    )


def _inner(path: str) -> str:
    with open(path) as f:
        text = f.read()
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    return re.sub(r"</?mujocoinclude>", "", text)


_RENAME = {
    **{f"robot:panda0_joint{i}": f"panda/joint{i}" for i in range(1, 8)},
    "robot:panda0_finger_joint1": "panda/finger_l",
    "robot:panda0_finger_joint2": "panda/finger_r",
}


def _panda_parts() -> tuple[str, str, str]:
    """The Panda's MJCF pieces: (assets + defaults, actuators, the body chain), absolute mesh paths."""
    d = _franka_dir()
    assets = _inner(os.path.join(d, "assets.xml"))
    assets = assets.replace('meshdir="franka_assets/meshes"', f'meshdir="{d}/meshes"')
    assets = re.sub(r"<option[^>]*/>", "", assets)
    parts = [assets, _inner(os.path.join(d, "actuator.xml")), _inner(os.path.join(d, "chain.xml"))]
    for old, new in _RENAME.items():
        parts = [t.replace(f'"{old}"', f'"{new}"') for t in parts]
    return parts[0], parts[1], parts[2]


@functools.cache
def _panda_xml(world: str = "", head: str = "") -> str:
    """The Panda's MJCF as one string; ``head`` and ``world`` add top-level and worldbody elements."""
    assets, actuators, chain = _panda_parts()
    return f'<mujoco model="robot_world">{assets}{actuators}{head}<worldbody>{world}{chain}</worldbody></mujoco>'


_STRONG = {f"panda0_joint{i}" for i in range(1, 5)}


def _finish_panda(spec: mujoco.MjSpec) -> None:
    """Add the TCP site, gravity compensation, and finger grip strength to a spec holding the Panda."""
    for body in spec.bodies:
        if body.name.startswith("panda0_"):
            body.gravcomp = 1.0
    link7 = spec.body("panda0_link7")
    link7.add_site(
        name="panda/tcp",
        pos=[0.0, 0.0, TCP_OFFSET],
        quat=[float(np.cos(-np.pi / 8)), 0.0, 0.0, float(np.sin(-np.pi / 8))],
        size=[0.006, 0.006, 0.006],
        rgba=[0.0, 1.0, 0.0, 0.0],
        group=4,
    )
    link7.add_geom(  # a probe at the TCP for distance queries; never collides, never drawn
        name="panda/tcp_probe",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.005, 0.0, 0.0],
        pos=[0.0, 0.0, TCP_OFFSET],
        contype=0,
        conaffinity=0,
        group=4,
        mass=0.0,
        rgba=[0.0, 1.0, 0.0, 0.0],
    )
    # A stiffer joint servo than the kitchen model's (which lags by up to 0.9 rad here), like the
    # real Panda's joint impedance controller; torque limits stay the Panda's (87 / 12 N·m).
    for geom in spec.geoms:  # finger pads: torsional friction is enough (condim 6 costs 2x)
        if geom.parent.name in ("panda0_leftfinger", "panda0_rightfinger") and geom.contype:
            geom.condim = 4
    for joint in spec.joints:
        if joint.name.startswith("panda/joint"):
            joint.damping = [5.0 if int(joint.name[-1]) <= 4 else 1.0, 0.0, 0.0]
            joint.armature = 0.1
    for act in spec.actuators:
        if "gripper" in act.name:
            kp, kv = 2000.0, 0.0  # a firm friction grip within the 70 N force range
        elif act.name in _STRONG:
            kp, kv = 2000.0, 120.0
        else:
            kp, kv = 500.0, 20.0
        act.gainprm[0] = kp
        act.biasprm[1] = -kp
        act.biasprm[2] = -kv


@functools.cache
def panda_kinematics_model() -> mujoco.MjModel:
    """The bare Panda (no scene) for IK: same base, same TCP site, same joint names."""
    spec = mujoco.MjSpec.from_string(_panda_xml())
    _finish_panda(spec)
    return spec.compile()


# ---------------------------------------------------------------------------------------------
# The table and the spatula


_TABLE = (
    (-0.25, 1.15),  # x extent of the table top (m)
    (-0.85, 0.75),  # y extent
    0.75,  # table height above the floor
)


def _static_xml(params: SceneParams) -> tuple[str, str]:
    """(worldbody elements, top-level elements) of the table, floor, lights and camera."""
    (x0, x1), (y0, y1), h = _TABLE
    cx, cy, sx, sy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    legs = "".join(
        f'<geom type="box" size="0.03 0.03 {h / 2 - 0.02}" pos="{lx} {ly} {-h / 2 - 0.02}" rgba=".6 .6 .6 1" contype="0" conaffinity="0"/>'
        for lx in (x0 + 0.05, x1 - 0.05)
        for ly in (y0 + 0.05, y1 - 0.05)
    )
    head = f"""
  <option timestep="{params.timestep}" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <global offwidth="{max(params.width, 640)}" offheight="{max(params.height, 480)}"/>
  </visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1=".35 .33 .3" rgb2=".3 .28 .26" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>"""
    world = f"""
    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 {-h}" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" size="{sx} {sy} 0.02" pos="{cx} {cy} -0.02" rgba=".82 .82 .8 1" friction="0.6 0.005 0.0001"/>
    {legs}
    <light name="light0" pos="0 0 2" dir="0 0 -1" castshadow="false"/>
    <light name="light1" pos="1 0 2" dir="0 0 -1" castshadow="false"/>
    <camera name="robot_camera" pos="1 0 1" fovy="{params.fovy}"/>"""
    return world, head


def _add_spatula(spec: mujoco.MjSpec) -> None:
    """A spatula (free body): handle along its z (held between the pads), blade at z ∈ [0.10, 0.14]."""
    body = spec.worldbody.add_body(name="spatula", pos=[0.0, 0.0, 1.0])
    body.add_freejoint(name="spatula/free")
    # The handle touches only one flat pad per finger (collision bit 2), not the fingers'
    # 14 capsules each: 8 contacts instead of 16-30, half the cost of a veggies step.
    common = dict(
        rgba=[0.15, 0.15, 0.18, 1.0],
        friction=[1.2, 0.01, 0.001],
        condim=4,
        contype=2,
        conaffinity=2,
    )
    for finger, sign in (("panda0_leftfinger", 1.0), ("panda0_rightfinger", -1.0)):
        spec.body(finger).add_geom(
            name=f"{finger}/spatula_pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.009, 0.005, 0.0275],
            pos=[0.0, sign * 0.004, 0.0625],
            contype=2,
            conaffinity=2,
            condim=4,
            friction=[1.2, 0.01, 0.001],
            mass=0.0,
            group=3,
            rgba=[0.5, 0.6, 0.7, 0.0],
        )
    body.add_geom(
        name="spatula/handle",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.008, SPATULA_HALF_THICKNESS, 0.065],
        pos=[0.0, 0.0, 0.04],
        mass=0.04,
        **common,
    )
    body.add_geom(
        name="spatula/blade",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.055, 0.002, 0.02],
        pos=[0.0, 0.0, SPATULA_REACH - 0.02],
        mass=0.02,
        rgba=[0.7, 0.7, 0.72, 1.0],
        friction=[0.4, 0.005, 0.0001],
    )
