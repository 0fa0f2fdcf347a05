"""palmcast: cast palm trajectories from one image.

Two rooms that never import each other: `palmcast.engine` (a generic, cached
experiment engine) and the study library (everything else). Only `stages/`
meets both.
"""

__version__ = "0.1.0"
