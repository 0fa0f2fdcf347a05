"""The one object library both worlds use: the paper's five manipulated objects, built into an MjSpec.

One module per object (``drawers``, ``door``, ``toaster``, ``bowl``, ``veggies``: its
Params and its builder), the shared :class:`~palmcast.world.objects.builder.Builder`,
the :class:`Handle` and :class:`Finish` value types every object's Params reuse
(``common``, ``handle``), and the entry points (``library``). Import the package:
``from palmcast.world import objects as ob``.

Kinds (``OBJECT_KINDS``): ``drawers`` (a stack of two drawers on slide joints),
``door`` (a cabinet door on a vertical hinge), ``toaster`` (a toaster oven whose
front opens on a horizontal hinge at its bottom edge), ``bowl`` (a free bowl
holding fruit) and ``veggies`` (a chopping board with free vegetable pieces).
Nothing here knows who manipulates the objects (human hand or robot).

**Object frame.** An object is placed by a :class:`Placement` ``(x, y, z, yaw)``:
its local origin is the centre of its footprint on the support surface at height
``z``; local ``+z`` is up; its *front* (where drawers pull out, doors and the
toaster open, and the bowl's grasp site sits) faces local ``-y``; ``yaw`` rotates
the local frame about world ``+z``. So an object with ``yaw = θ`` faces world
direction ``(sin θ, −cos θ, 0)``.

**Names.** Every element is prefixed with the instance name and a slash, e.g.
``drawers/top_slide``. :class:`ObjectInfo` lists the joints, bodies, sites and
geoms one call created, so callers never build names by hand.

**Joints.** All articulations are limited, damped and signed so that ``0`` is
closed and the upper limit is fully open:

================  =====================  ======  =========================
kind              joint (role)           type    axis in the object frame
================  =====================  ======  =========================
drawers           ``top``, ``bottom``    slide   ``(0, −1, 0)`` (outwards)
door              ``hinge``              hinge   ``(0, 0, ∓1)`` (hinge left/right)
toaster           ``hinge``              hinge   ``(1, 0, 0)`` (top falls outwards)
bowl              ``free``               free    –
veggies           ``piece0..N−1``        free    –
================  =====================  ======  =========================

**Sites** (role -> site): drawers ``top_handle``, ``bottom_handle``; door and
toaster ``handle``; bowl ``grasp`` (rim, front side) and ``centre``; veggies
``board`` (board top centre) and ``piece<i>``. Handle sites are oriented with
site ``x`` along the handle bar, site ``z`` the outward normal of the surface the
handle sits on (so ``−z`` is the direction of approach, and pulling along ``+z``
opens a drawer). They move with the part they belong to.

**Contacts.** Each moving part has contact excludes with its carcass (and the
two drawers with each other), or articulated boxes would rest in dozens of
contacts. Collision geoms are in ``contype = conaffinity = 1``; purely visual
geoms (bowl mesh, decor) have ``contype = conaffinity = 0`` and geom group 1.

**State.** :func:`read_state` returns an :class:`ObjectState`: joint values for
articulations (drawer slide positions in metres, door/toaster hinge angles in
radians) and free-body poses ``(x, y, z, qw, qx, qy, qz)`` in world coordinates
(bowl, each veggie piece). :func:`apply_state` sets the joint values of a
compiled model (free bodies start where the builder put them).

Use::

    spec = mujoco.MjSpec()
    info = build_object(spec, "drawers", "drawers", Placement(0.5, 0.0, 0.0, 0.0),
                        DrawersParams(handle=Handle(shape="knob")), {"top": 0.1})
    model = spec.compile(); data = mujoco.MjData(model)
    apply_state(model, data, info, info.initial_state); mujoco.mj_forward(model, data)
    read_state(model, data, info).joints["top"]   # 0.1
"""

from palmcast.world.objects.bowl import BowlParams
from palmcast.world.objects.common import (
    RGBA,
    Finish,
    JointDynamics,
    ObjectError,
    ObjectInfo,
    ObjectState,
    Placement,
    WorldError,
    tilt_angle,
)
from palmcast.world.objects.door import DoorParams
from palmcast.world.objects.drawers import DrawersParams
from palmcast.world.objects.handle import HANDLE_SHAPES, Handle, HandleShape
from palmcast.world.objects.library import (
    OBJECT_KINDS,
    ObjectKind,
    ObjectParams,
    apply_state,
    build_object,
    default_params,
    joint_axis_world,
    read_state,
    site_frame,
)
from palmcast.world.objects.toaster import ToasterParams
from palmcast.world.objects.veggies import VeggiesParams

__all__ = [
    "HANDLE_SHAPES",
    "OBJECT_KINDS",
    "RGBA",
    "BowlParams",
    "DoorParams",
    "DrawersParams",
    "Finish",
    "Handle",
    "HandleShape",
    "JointDynamics",
    "ObjectError",
    "ObjectInfo",
    "ObjectKind",
    "ObjectParams",
    "ObjectState",
    "Placement",
    "ToasterParams",
    "VeggiesParams",
    "WorldError",
    "apply_state",
    "build_object",
    "default_params",
    "joint_axis_world",
    "read_state",
    "site_frame",
    "tilt_angle",
]
