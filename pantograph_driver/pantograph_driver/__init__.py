"""pantograph_driver: the servo driver's pure core (no ROS import).

* :mod:`pantograph_driver.backend` -- :class:`ServoBackend` interface, :class:`BackendError`,
  :func:`make_backend` factory (the backends registered as ``pantograph.backends`` entry points;
  implementations imported lazily).
* :mod:`pantograph_driver.safety` -- :class:`SafetyLayer`, identical for every backend.
* :mod:`pantograph_driver.quanser_backend` -- Quanser Q2-USB through the HIL API
  (the vendor SDK is imported only when the backend is opened).
"""

from .backend import (
    JOINT_NAMES,
    BackendError,
    ServoBackend,
    available_backends,
    make_backend,
    register_backend,
)
from .quanser_backend import QuanserBackend
from .safety import HARD_VOLTAGE_LIMIT, SafetyConfig, SafetyLayer, SafetyState

__all__ = [
    "JOINT_NAMES",
    "BackendError",
    "ServoBackend",
    "available_backends",
    "make_backend",
    "register_backend",
    "QuanserBackend",
    "HARD_VOLTAGE_LIMIT",
    "SafetyConfig",
    "SafetyLayer",
    "SafetyState",
]
