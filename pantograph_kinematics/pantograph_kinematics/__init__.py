"""pantograph_kinematics.

Linkage geometry, safe workspace and Cartesian path timing for the 2-DOF Quanser pantograph (pure
Python core, no ROS import; the ROS nodes live beside it).

Modules: :mod:`.kinematics` (FK, IK, linkage points), :mod:`.differential`
(Jacobian, velocity and acceleration maps, joint references), :mod:`.workspace` (safe workspace
checks), :mod:`.paths` (trajectories), :mod:`.workspace_map` (PNG maps).
"""

from .differential import jacobian  # noqa: F401
from .kinematics import (  # noqa: F401
    DEFAULT_LINKAGE,
    Linkage,
    forward_kinematics,
    inches_to_m,
    inverse_kinematics,
    m_to_inches,
)
from .workspace import Violation, Workspace, WorkspaceLimits  # noqa: F401
