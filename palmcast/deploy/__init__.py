"""Deployment: predicted palm trajectories → robot motions in the simulated robot world.

- ``inverse_projection``: rows ``h`` (T, 8) → 3D palm poses (camera and base
  frames) with a depth rule (known table height, or the depth image).
- ``gripper``: the palm-to-TCP offset and hand-to-gripper rotation.
- ``ik``: mink IK on the Panda TCP with the paper's tolerances.
- ``execute``: waypoints → IK → physics, gripper logic, scoring.

Import the modules themselves (this file imports nothing heavy)::

    from palmcast.deploy.execute import execute_trajectory, ExecuteParams
    from palmcast.deploy.inverse_projection import CameraCalibration
"""

from palmcast.deploy.errors import DeployError, DeployInputError, IKError

__all__ = ["DeployError", "DeployInputError", "IKError"]
