"""Kitchen layouts: seeded, varied, compiled with all five objects and one moving camera."""

from __future__ import annotations

import numpy as np

from palmcast.world import kitchen as kt
from palmcast.world import objects as ob


def test_layout_is_seeded_and_varied() -> None:
    a = kt.sample_layout(np.random.default_rng(5))
    b = kt.sample_layout(np.random.default_rng(5))
    c = kt.sample_layout(np.random.default_rng(6))
    assert repr(a) == repr(b)
    assert a.placements != c.placements
    assert set(a.placements) == set(ob.OBJECT_KINDS)


def test_kitchen_compiles_with_every_object_and_initial_state() -> None:
    lay = kt.sample_layout(np.random.default_rng(1))
    lay = kt.KitchenLayout(
        **{**lay.__dict__, "initial_state": {"drawers": {"top": 0.1}, "door": {"hinge": 0.5}}}
    )
    kit = kt.build_kitchen(lay, "left")
    assert set(kit.objects) == set(ob.OBJECT_KINDS)
    data = kit.new_data()
    assert ob.read_state(kit.model, data, kit.objects["drawers"]).joints["top"] == 0.1
    assert ob.read_state(kit.model, data, kit.objects["door"]).joints["hinge"] == 0.5
    assert kit.camera_id >= 0
    # objects stand on the counter, inside it
    for kind, p in lay.placements.items():
        assert p.z == lay.counter_height
        assert abs(p.x) < lay.counter_half[0] and abs(p.y) < lay.counter_half[1], kind
