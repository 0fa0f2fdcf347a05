"""Kitchen scenes for the smoke world: a counter with the five objects, clutter, lights and textures.

World frame: ``+z`` up, the counter top at ``z = counter_height``; the person
stands on the ``−y`` side and faces ``+y``; the back wall is at ``y = wall_y``.
The three tall objects (drawers, door cabinet, toaster) stand along the back
of the counter, the bowl and the chopping board at its ends, all facing ``−y``
(yaw jitter only); the tall ones in a random order at x ≈ −0.5, 0, 0.5, the
bowl and the board at the two ends (x ≈ ±0.93), clear of everything that opens. :func:`sample_layout` draws a
:class:`KitchenLayout` from a seeded generator; :func:`build_kitchen` turns it
(plus a hand) into a compiled model. Same layout => same model.

Rendering is kept cheap for software OpenGL: no shadows (they cost about 25× on
llvmpipe), ``offsamples = 0``, no reflections (:func:`render_flags` applies them to a scene).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from palmcast.world import objects as ob
from palmcast.world.human_hand import HandInfo, hand_spec

__all__ = [
    "VIEW_CAMERA",
    "Kitchen",
    "KitchenLayout",
    "build_kitchen",
    "render_flags",
    "sample_layout",
    "vary_appearance",
]

VIEW_CAMERA = "view"  # the one camera; scripts move it per frame (model.cam_pos / cam_quat)
RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class Clutter:
    """A decor item on the counter: ``box`` or ``cylinder`` with half-sizes, at (x, y) on the counter."""

    shape: str
    size: tuple[float, float, float]
    xy: tuple[float, float]
    rgba: RGBA


@dataclass(frozen=True)
class Light:
    """A light: position (world), direction, diffuse intensity (grey)."""

    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: float


@dataclass(frozen=True)
class KitchenLayout:
    """Everything that makes one kitchen scene (all drawn by :func:`sample_layout`)."""

    counter_height: float = 0.90
    # half extents in x and y; front edge at y = −half_y
    counter_half: tuple[float, float] = (1.2, 0.33)
    wall_y: float = 0.36
    placements: dict[str, ob.Placement] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    initial_state: dict[str, dict[str, float]] = field(default_factory=dict)
    counter_rgba: RGBA = (0.85, 0.85, 0.82, 1.0)
    counter_rgb2: tuple[float, float, float] = (0.6, 0.6, 0.6)
    wall_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.9, 0.9, 0.85),
        (0.8, 0.8, 0.75),
    )
    floor_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.4, 0.3, 0.2),
        (0.3, 0.22, 0.15),
    )
    clutter: tuple[Clutter, ...] = ()
    lights: tuple[Light, ...] = ()
    ambient: float = 0.3
    skin_rgba: RGBA = (0.9, 0.7, 0.5, 1.0)
    wall: bool = True  # False: an open-plan kitchen, nothing behind the counter but the floor

    @property
    def counter_top(self) -> float:
        return self.counter_height


_WOODS: tuple[RGBA, ...] = (
    (0.62, 0.45, 0.30, 1.0), (0.45, 0.30, 0.18, 1.0), (0.80, 0.68, 0.50, 1.0),
    (0.92, 0.92, 0.90, 1.0), (0.25, 0.35, 0.45, 1.0), (0.55, 0.20, 0.18, 1.0),
    (0.30, 0.45, 0.30, 1.0), (0.20, 0.20, 0.22, 1.0),
)  # fmt: skip
_METALS: tuple[RGBA, ...] = (
    (0.75, 0.75, 0.78, 1.0),
    (0.15, 0.15, 0.15, 1.0),
    (0.85, 0.70, 0.35, 1.0),
)
_SKINS: tuple[RGBA, ...] = (
    (0.95, 0.78, 0.65, 1.0), (0.88, 0.66, 0.50, 1.0), (0.72, 0.52, 0.38, 1.0),
    (0.55, 0.38, 0.26, 1.0), (0.40, 0.27, 0.18, 1.0),
)  # fmt: skip


def _pick(rng: np.random.Generator, items: tuple[Any, ...]) -> Any:
    return items[int(rng.integers(len(items)))]


def _jitter_rgba(rng: np.random.Generator, c: RGBA, amount: float = 0.06) -> RGBA:
    v = np.clip(np.asarray(c[:3]) + rng.uniform(-amount, amount, 3), 0.0, 1.0)
    return (float(v[0]), float(v[1]), float(v[2]), 1.0)


def sample_layout(rng: np.random.Generator) -> KitchenLayout:
    """A random kitchen: object order, sizes, colours, handle shapes, clutter, lights, textures."""
    h = float(rng.uniform(0.86, 0.95))
    tall = ["drawers", "door", "toaster"]
    rng.shuffle(tall)
    small = ["bowl", "veggies"]
    rng.shuffle(small)
    placements: dict[str, ob.Placement] = {}
    for k, kind in enumerate(tall):
        x = (-0.5 + 0.5 * k) + rng.uniform(-0.03, 0.03)
        placements[kind] = ob.Placement(
            x, float(0.14 + rng.uniform(-0.02, 0.02)), h, float(rng.uniform(-0.15, 0.15))
        )
    # the bowl and the board stand at the two ends, clear of where drawers, door and toaster
    # open, and never between the head and a tall object at a robot-camera angle
    for k, kind in enumerate(small):
        x = (-0.93 + 1.86 * k) + rng.uniform(-0.03, 0.03)
        placements[kind] = ob.Placement(
            float(x), float(-0.14 + rng.uniform(-0.02, 0.02)), h, float(rng.uniform(-0.3, 0.3))
        )
    sz = lambda lo=0.9, hi=1.1: float(rng.uniform(lo, hi))  # noqa: E731
    handle = lambda: "bar" if rng.random() < 0.7 else "knob"  # noqa: E731
    params = {
        "drawers": ob.DrawersParams(
            width=0.40 * sz(), depth=0.36, drawer_height=0.13 * sz(0.9, 1.15),
            carcass=ob.Finish(_jitter_rgba(rng, _pick(rng, _WOODS))), front=ob.Finish(_jitter_rgba(rng, _pick(rng, _WOODS))),
            handle=replace(ob.DrawersParams.handle, rgba=_pick(rng, _METALS), shape=handle()),
        ),
        "door": ob.DoorParams(
            width=0.38 * sz(), height=0.46 * sz(0.9, 1.1), hinge_side="left" if rng.random() < 0.5 else "right",
            carcass=ob.Finish(_jitter_rgba(rng, _pick(rng, _WOODS))), door=ob.Finish(_jitter_rgba(rng, _pick(rng, _WOODS))),
            handle=replace(ob.DoorParams.handle, rgba=_pick(rng, _METALS), shape=handle()),
        ),
        "toaster": ob.ToasterParams(
            width=0.38 * sz(0.92, 1.08), height=0.23 * sz(0.9, 1.1),
            body=ob.Finish(_jitter_rgba(rng, _pick(rng, ((0.2, 0.2, 0.22, 1.0), (0.75, 0.75, 0.78, 1.0), (0.6, 0.1, 0.1, 1.0))))),
            door=ob.Finish(_jitter_rgba(rng, (0.55, 0.56, 0.58, 1.0))), handle=replace(ob.ToasterParams.handle, rgba=_pick(rng, _METALS)),
        ),
        "bowl": ob.BowlParams(
            radius=0.085 * sz(), finish=ob.Finish(_jitter_rgba(rng, _pick(rng, ((0.9, 0.88, 0.8, 1.0), (0.2, 0.4, 0.7, 1.0), (0.8, 0.3, 0.2, 1.0))))),
            n_fruit=int(rng.integers(2, 5)),
        ),
        "veggies": ob.VeggiesParams(
            board_size=(0.34 * sz(), 0.24 * sz()), board=ob.Finish(_jitter_rgba(rng, (0.78, 0.60, 0.38, 1.0))),
            n_pieces=int(rng.integers(4, 7)),
        ),
    }  # fmt: skip
    clutter = []
    for _ in range(int(rng.integers(2, 5))):
        shape = "box" if rng.random() < 0.5 else "cylinder"
        size = (
            float(rng.uniform(0.025, 0.06)),
            float(rng.uniform(0.025, 0.06)),
            float(rng.uniform(0.04, 0.12)),
        )
        side = -1 if rng.random() < 0.5 else 1
        xy = (float(side * rng.uniform(0.95, 1.12)), float(rng.uniform(0.12, 0.27)))
        clutter.append(
            Clutter(
                shape,
                size,
                xy,
                _jitter_rgba(rng, (rng.random(), rng.random(), rng.random(), 1.0), 0.0),
            )
        )
    lights = []
    for _ in range(int(rng.integers(1, 3))):
        pos = (
            float(rng.uniform(-1.0, 1.0)),
            float(rng.uniform(-1.2, 0.0)),
            float(h + rng.uniform(1.0, 1.6)),
        )
        d = np.array([0.0, 0.15, h]) - np.array(pos)
        d = d / np.linalg.norm(d)
        lights.append(
            Light(pos, (float(d[0]), float(d[1]), float(d[2])), float(rng.uniform(0.35, 0.7)))
        )
    wall = _jitter_rgba(rng, (0.88, 0.87, 0.82, 1.0), 0.1)
    return KitchenLayout(
        counter_height=h,
        placements=placements,
        params=params,
        initial_state={},
        counter_rgba=_jitter_rgba(
            rng,
            _pick(rng, ((0.85, 0.85, 0.82, 1.0), (0.3, 0.3, 0.32, 1.0), (0.7, 0.6, 0.45, 1.0))),
            0.05,
        ),
        counter_rgb2=tuple(float(v) for v in rng.uniform(0.3, 0.8, 3)),  # type: ignore[arg-type]
        wall_rgb=(wall[:3], tuple(float(v) * 0.92 for v in wall[:3])),  # type: ignore[arg-type]
        floor_rgb=(
            tuple(float(v) for v in rng.uniform(0.2, 0.6, 3)),
            tuple(float(v) for v in rng.uniform(0.1, 0.4, 3)),
        ),  # type: ignore[arg-type]
        clutter=tuple(clutter),
        lights=tuple(lights),
        ambient=float(rng.uniform(0.2, 0.4)),
        skin_rgba=_pick(rng, _SKINS),
    )


def _any_colour(rng: np.random.Generator, lo: float = 0.05, hi: float = 0.95) -> RGBA:
    v = rng.uniform(lo, hi, 3)
    return (float(v[0]), float(v[1]), float(v[2]), 1.0)


def vary_appearance(layout: KitchenLayout, rng: np.random.Generator) -> KitchenLayout:
    """The same kitchen (objects, places, sizes, states) with its look drawn from a much wider
    range, as real kitchens differ (``synthesize.appearance: varied``, docs/smoke-world.md):
    surfaces and object bodies of any colour, a wall or none (open plan), one to three lights
    of any strength, any ambient level. Drawn from its own generator, so the kitchen's layout
    is the one ``sample_layout`` drew. Nothing here is the robot world's: its table, textures
    and lights are fixed values there, and these are continuous draws."""
    p = dict(layout.params)
    fin = lambda: ob.Finish(_any_colour(rng))  # noqa: E731
    p["drawers"] = replace(p["drawers"], carcass=fin(), front=fin())
    p["door"] = replace(p["door"], carcass=fin(), door=fin())
    p["toaster"] = replace(p["toaster"], body=fin())
    p["bowl"] = replace(p["bowl"], finish=fin())
    p["veggies"] = replace(p["veggies"], board=fin())
    h = layout.counter_height
    lights = []
    for _ in range(int(rng.integers(1, 4))):
        pos = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-1.8, 0.2), h + rng.uniform(0.6, 2.0)])
        d = np.array([rng.uniform(-0.4, 0.4), 0.15, h]) - pos
        d = d / np.linalg.norm(d)
        lights.append(Light(tuple(float(v) for v in pos), tuple(float(v) for v in d), float(rng.uniform(0.2, 0.9))))  # type: ignore[arg-type]
    wall = _any_colour(rng)
    return replace(
        layout,
        params=p,
        counter_rgba=_any_colour(rng),
        counter_rgb2=tuple(float(v) for v in rng.uniform(0.05, 0.95, 3)),  # type: ignore[arg-type]
        wall_rgb=(wall[:3], tuple(float(v) * float(rng.uniform(0.6, 1.0)) for v in wall[:3])),  # type: ignore[arg-type]
        floor_rgb=(tuple(float(v) for v in rng.uniform(0.02, 0.7, 3)),
                   tuple(float(v) for v in rng.uniform(0.02, 0.5, 3))),  # type: ignore[arg-type]
        lights=tuple(lights),
        ambient=float(rng.uniform(0.1, 0.5)),
        wall=bool(rng.random() < 0.6),
    )


def thin_layout(layout: KitchenLayout, acted: set[str], rng: np.random.Generator, keep: float = 0.3) -> KitchenLayout:
    """The same kitchen holding fewer objects, placed more freely (``synthesize.composition: varied``,
    docs/smoke-world.md): the objects the video acts on stay, every other stays with probability
    ``keep``, and so does each clutter item. Each object left moves along the counter within the
    room its absent neighbours free (never into a neighbour's slot) and turns up to ±0.35 rad, so the
    acted object is often alone on the counter, anywhere along it. Drawn from its own generator, so
    the layout ``sample_layout`` drew is otherwise unchanged."""
    kinds = [k for k in layout.placements if k in acted or rng.random() < keep]
    slots = sorted(layout.placements.items(), key=lambda kv: kv[1].x)
    xs = [pl.x for _, pl in slots]
    placements: dict[str, ob.Placement] = {}
    for i, (kind, pl) in enumerate(slots):
        if kind not in kinds:
            continue
        # free room: half-way to the nearest kept neighbour on each side, at most 0.35 m
        left = next((xs[j] for j in range(i - 1, -1, -1) if slots[j][0] in kinds), None)
        right = next((xs[j] for j in range(i + 1, len(slots)) if slots[j][0] in kinds), None)
        lo = max(-0.35, -(pl.x - left) / 2 + 0.25) if left is not None else -0.35
        hi = min(0.35, (right - pl.x) / 2 - 0.25) if right is not None else 0.35
        dx = float(rng.uniform(min(lo, 0.0), max(hi, 0.0)))
        x = float(np.clip(pl.x + dx, -layout.counter_half[0] + 0.25, layout.counter_half[0] - 0.25))
        placements[kind] = replace(pl, x=x, yaw=float(np.clip(pl.yaw + rng.uniform(-0.2, 0.2), -0.35, 0.35)))
    clutter = tuple(c for c in layout.clutter if rng.random() < keep)
    initial = {k: v for k, v in layout.initial_state.items() if k in placements}
    return replace(layout, placements=placements, clutter=clutter, initial_state=initial)


@dataclass
class Kitchen:
    """A compiled kitchen: the model, its object infos by kind, the hand's names and the camera id."""

    model: mujoco.MjModel
    objects: dict[str, ob.ObjectInfo]
    hand: HandInfo
    layout: KitchenLayout
    camera_id: int

    def new_data(self) -> mujoco.MjData:
        """A fresh ``MjData`` with the layout's initial object states applied and kinematics run."""
        data = mujoco.MjData(self.model)
        for kind, info in self.objects.items():
            ob.apply_state(self.model, data, info, self.layout.initial_state.get(kind, {}))
        mujoco.mj_kinematics(self.model, data)
        return data


def build_kitchen(layout: KitchenLayout, hand_side: str = "right") -> Kitchen:
    """Compile ``layout`` with a hand of ``hand_side`` into a :class:`Kitchen`."""
    spec, hand = hand_spec(hand_side, layout.skin_rgba)
    spec.visual.headlight.ambient = [layout.ambient] * 3
    spec.visual.headlight.diffuse = [0.25] * 3
    spec.visual.headlight.specular = [0.0] * 3
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.visual.map.znear = 0.01
    h = layout.counter_height
    hx, hy = layout.counter_half
    w = spec.worldbody
    spec.add_texture(name="tex_floor", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=list(layout.floor_rgb[0]), rgb2=list(layout.floor_rgb[1]), width=256, height=256)  # fmt: skip
    spec.add_material(name="mat_floor", textures=["", "tex_floor"], texrepeat=[8, 8])
    spec.add_texture(name="tex_wall", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=list(layout.wall_rgb[0]), rgb2=list(layout.wall_rgb[1]), width=128, height=128)  # fmt: skip
    spec.add_material(name="mat_wall", textures=["", "tex_wall"], texrepeat=[12, 6])
    spec.add_texture(name="tex_counter", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     rgb1=list(layout.counter_rgba[:3]), rgb2=list(layout.counter_rgb2), mark=mujoco.mjtMark.mjMARK_RANDOM,
                     random=0.05, markrgb=list(layout.counter_rgb2), width=256, height=256)  # fmt: skip
    spec.add_material(name="mat_counter", textures=["", "tex_counter"], texrepeat=[3, 3])
    w.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4, 4, 0.1], material="mat_floor"
    )
    w.add_geom(
        name="counter",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, 0.02],
        pos=[0, 0, h - 0.02],
        material="mat_counter",
    )
    w.add_geom(name="counter_base", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx - 0.02, hy - 0.04, (h - 0.04) / 2],
               pos=[0, 0.02, (h - 0.04) / 2], rgba=list(_darker(layout.counter_rgba)))  # fmt: skip
    if layout.wall:
        w.add_geom(
            name="wall",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[2.5, 0.02, 1.4],
            pos=[0, layout.wall_y + 0.02, 1.4],
            material="mat_wall",
        )
        w.add_geom(name="upper_cabinets", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, 0.17, 0.35],
                   pos=[0, layout.wall_y - 0.17, h + 0.62 + 0.35], rgba=list(_darker(layout.counter_rgba, 0.9)))  # fmt: skip
    for k, c in enumerate(layout.clutter):
        gtype = mujoco.mjtGeom.mjGEOM_BOX if c.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
        size = list(c.size) if c.shape == "box" else [c.size[0], c.size[2], 0.0]
        w.add_geom(
            name=f"clutter{k}",
            type=gtype,
            size=size,
            pos=[c.xy[0], c.xy[1], h + c.size[2]],
            rgba=list(c.rgba),
        )
    for k, li in enumerate(layout.lights):
        w.add_light(name=f"light{k}", pos=list(li.pos), dir=list(li.dir), diffuse=[li.diffuse] * 3,
                    specular=[0.1] * 3, castshadow=False)  # fmt: skip
    w.add_camera(name=VIEW_CAMERA, pos=[0, -0.6, h + 0.6], fovy=55.0)
    infos: dict[str, ob.ObjectInfo] = {}
    for kind in ob.OBJECT_KINDS:
        if kind in layout.placements:
            infos[kind] = ob.build_object(
                spec,
                kind,
                kind,
                layout.placements[kind],
                layout.params.get(kind),
                layout.initial_state.get(kind),
            )
    model = spec.compile()
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, VIEW_CAMERA)
    return Kitchen(model=model, objects=infos, hand=hand, layout=layout, camera_id=cam)


def _darker(c: RGBA, f: float = 0.7) -> RGBA:
    return (c[0] * f, c[1] * f, c[2] * f, 1.0)


def render_flags(scene: mujoco.MjvScene) -> None:
    """Cheap rendering (see the module docstring): shadows and reflections off. Call after ``update_scene``."""
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
