"""The robot's scenes are held out of every human video: its objects' parameters never appear there."""

from __future__ import annotations

from dataclasses import asdict

from palmcast.synth.dataset import SynthParams, plan_dataset
from palmcast.world import robot as rw


def test_no_kitchen_object_uses_the_robot_worlds_object_parameters() -> None:
    plans = plan_dataset(SynthParams(clips_per_task=6))
    for kind in ("drawers", "door", "toaster", "bowl", "veggies"):
        robot = asdict(rw.object_params(kind))
        for plan in plans:
            human = asdict(plan.layout.params[kind])
            same = {k for k in robot if k in human and human[k] == robot[k] and k not in ("dynamics",)}
            # sizes and body colours are drawn per kitchen; none equals the robot's object
            drawn = {"drawers": {"width", "drawer_height", "carcass_rgba", "front_rgba"},
                     "door": {"width", "height", "carcass_rgba", "door_rgba"}, "toaster": {"width", "height", "body_rgba"},
                     "bowl": {"radius", "rgba"}, "veggies": {"board_size", "board_rgba"}}[kind]
            assert not same & drawn, (kind, plan.video_id, same & drawn)
            assert human != robot
