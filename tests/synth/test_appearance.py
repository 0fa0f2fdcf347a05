"""`synthesize.appearance: varied`: the same kitchens, their look drawn widely (domain randomisation)."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from palmcast.synth.dataset import SynthError, SynthParams, plan_dataset
from palmcast.world import kitchen as kt
from palmcast.world import robot as rw


def _look(layout: kt.KitchenLayout) -> tuple:
    return (layout.counter_rgba, layout.wall_rgb, layout.floor_rgb, layout.lights, layout.ambient, layout.wall)


def test_varied_keeps_every_kitchens_layout_and_redraws_its_look() -> None:
    base = plan_dataset(SynthParams(clips_per_task=4))
    varied = plan_dataset(SynthParams(clips_per_task=4, appearance="varied"))
    assert [p.tasks for p in base] == [p.tasks for p in varied]  # same videos, same actions
    for b, v in zip(base, varied, strict=True):
        assert b.layout.placements == v.layout.placements
        assert b.layout.initial_state == v.layout.initial_state
        assert b.layout.counter_height == v.layout.counter_height
        assert b.layout.params["drawers"].width == v.layout.params["drawers"].width  # sizes kept
        assert _look(b.layout) != _look(v.layout)
    walls = [v.layout.wall for v in varied]
    assert any(walls) and not all(walls)  # some open-plan kitchens, some with a wall
    counters = np.array([v.layout.counter_rgba[:3] for v in varied])
    assert counters.std(0).min() > 0.15  # spread over the colour cube, not a short list


def test_varied_kitchens_still_hold_no_robot_object() -> None:
    for plan in plan_dataset(SynthParams(clips_per_task=4, appearance="varied")):
        for kind in ("drawers", "door", "toaster", "bowl", "veggies"):
            assert asdict(plan.layout.params[kind]) != asdict(rw.object_params(kind))


def test_an_open_plan_kitchen_compiles_without_its_wall() -> None:
    layout = kt.vary_appearance(kt.sample_layout(np.random.default_rng(3)), np.random.default_rng(0))
    open_plan = kt.KitchenLayout(**{**layout.__dict__, "wall": False})
    names = {open_plan_model.geom(i).name for open_plan_model in [kt.build_kitchen(open_plan).model]
             for i in range(open_plan_model.ngeom)}
    assert "wall" not in names and "upper_cabinets" not in names and "counter" in names
    walled = kt.build_kitchen(kt.KitchenLayout(**{**layout.__dict__, "wall": True})).model
    assert "wall" in {walled.geom(i).name for i in range(walled.ngeom)}


def test_an_unknown_appearance_is_refused_by_name() -> None:
    with pytest.raises(SynthError, match="appearance='cartoon'"):
        SynthParams(appearance="cartoon")


def test_varied_composition_keeps_the_acted_objects_and_thins_the_rest() -> None:
    from palmcast.synth.vocabulary import task

    base = plan_dataset(SynthParams(clips_per_task=4, actions_per_video=(1, 2)))
    thin = plan_dataset(SynthParams(clips_per_task=4, actions_per_video=(1, 2), composition="varied"))
    assert [p.tasks for p in base] == [p.tasks for p in thin]  # the same videos and actions
    counts = []
    for b, t in zip(base, thin, strict=True):
        kinds = set(t.layout.placements)
        assert {task(x).kind for x in t.tasks} <= kinds  # every acted object stays
        assert kinds <= set(b.layout.placements)
        assert set(t.initial) == set(t.layout.initial_state) <= kinds  # no state for an absent object
        xs = sorted((t.layout.placements[k].x, k) for k in kinds)
        for (x0, k0), (x1, k1) in zip(xs, xs[1:], strict=False):  # moved objects never reach a kept neighbour
            assert x1 - x0 >= 0.42 or x1 - x0 >= (b.layout.placements[k1].x - b.layout.placements[k0].x) - 1e-9
        counts.append(len(kinds))
    assert min(counts) == 1 and max(counts) >= 3  # single-object kitchens, and fuller ones
    moved = [abs(t.layout.placements[k].x - b.layout.placements[k].x) for b, t in zip(base, thin, strict=True) for k in t.layout.placements]
    assert max(moved) > 0.1


def test_single_composition_keeps_only_the_acted_objects() -> None:
    from palmcast.synth.vocabulary import task

    base = plan_dataset(SynthParams(clips_per_task=4, actions_per_video=(1, 2)))
    alone = plan_dataset(SynthParams(clips_per_task=4, actions_per_video=(1, 2), composition="single"))
    assert [p.tasks for p in base] == [p.tasks for p in alone]  # the same videos and actions
    for p in alone:
        assert set(p.layout.placements) == {task(x).kind for x in p.tasks}
        assert p.layout.clutter == ()
    assert any(len(p.layout.placements) == 1 for p in alone)


def test_a_single_object_kitchen_compiles_and_records_nothing_absent() -> None:
    layout = kt.sample_layout(np.random.default_rng(5))
    layout = kt.KitchenLayout(**{**layout.__dict__, "initial_state": {"door": {"hinge": 0.0}, "drawers": {"top": 0.0}}})
    alone = kt.thin_layout(layout, {"door"}, np.random.default_rng(1), keep=0.0)
    assert set(alone.placements) == {"door"} and alone.clutter == () and set(alone.initial_state) == {"door"}
    assert set(kt.build_kitchen(alone).objects) == {"door"}


def test_an_unknown_composition_is_refused_by_name() -> None:
    with pytest.raises(SynthError, match="composition='sparse'"):
        SynthParams(composition="sparse")
