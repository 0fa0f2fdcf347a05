"""The simulated worlds: the ground floor of the study library.

- ``palmcast.world.objects``: the one object library (drawers, door, toaster,
  bowl, veggies) that both the human smoke world and the robot world build on.
- ``palmcast.world.kitchen``: kitchen scenes for the smoke world (counter,
  clutter, lights, textures, object layouts).
- ``palmcast.world.human_hand``: the Adroit hand with forearm, and its mapping to
  FrankMocap's 21 OpenPose joints.
- ``palmcast.world.robot_camera`` / ``palmcast.world.robot``: the robot world.

This package file imports nothing, so importing one world module does not pull
in the others (and cache keys stay narrow): import the modules themselves.
"""
