"""The state observers for both joints at once (report 6.1-6.3), by the names they had here.

Each lives in its own module: :mod:`~pantograph_control.derivative_observer` (filtered
derivative, 6.1), :mod:`~pantograph_control.luenberger_observer` (6.2),
:mod:`~pantograph_control.kalman_observer` (6.3); their interface, the estimate and the
model-based base are in :mod:`~pantograph_control.observer_base`, what they share with the
controllers in :mod:`~pantograph_control.law_common`. Estimates in rad and rad/s, voltages in V,
periods in s.

Imports stay light: the designs use ``design_numerics`` (numpy + scipy.linalg), so no observer
loads python-control (and matplotlib) or ``scipy.signal``; filterpy is imported only by the
propagated Kalman filter (``steady_state=False``).
"""
from __future__ import annotations

from .derivative_observer import DerivativeObserver
from .kalman_observer import KalmanObserver
# (the private names: the compiled kernels' module and the input checks, as they were here)
from .law_common import _PLAIN, _ccore, _vec2, _want_compiled  # noqa: F401
from .law_common import as_joint_models, compiled_core_available
from .luenberger_observer import LuenbergerObserver
from .observer_base import Observer, ObserverOutput

__all__ = [
    "ObserverOutput",
    "Observer",
    "DerivativeObserver",
    "LuenbergerObserver",
    "KalmanObserver",
    "as_joint_models",
    "compiled_core_available",
]

