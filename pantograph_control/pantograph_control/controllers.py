"""The joint controllers for both joints at once (report 5.1, 5.2, 6.1-6.3), re-exported.

The names are the ones this module always had; each part lives in its own module: the interface and
the shared base (saturation, dead-zone compensation, feed-forward, bumpless reset) in
:mod:`~pantograph_control.controller_base`, P and PV in :mod:`~pantograph_control.pv_controllers`,
state feedback with integral action in :mod:`~pantograph_control.state_feedback_controller`, the
names and defaults in :mod:`~pantograph_control.controller_defaults`, and the builders by name
(:func:`make_controller`, :func:`make_observer`) in :mod:`~pantograph_control.law_factories`.
References in rad, rad/s, rad/s^2, commands in V, rates in Hz.
"""
from __future__ import annotations

from .controller_base import Controller
from .controller_defaults import (CONTROLLER_NAMES, DEFAULT_LQ_BANDWIDTH, DEFAULT_LQ_R,
                                  DEFAULT_STATE_FEEDBACK_POLES, FRICTION_DEFAULTS, FRICTION_KEYS,
                                  KALMAN_BAND_GAIN, OBSERVER_DEAD_ZONE, OBSERVER_FRICTION,
                                  OBSERVER_NAMES, PREDICTED_PAIRS, STICTION_DEFAULTS,
                                  TRACKING_DIRECTION_SMOOTHING, TRACKING_INTEGRATOR_DEADBAND)
from .law_factories import (build_derivative, build_kalman, build_luenberger, build_p, build_pv,
                            build_state_feedback, make_controller, make_observer)
from .pv_controllers import PController, PVController
from .state_feedback_controller import StateFeedbackController

__all__ = [
    "Controller",
    "PController",
    "PVController",
    "StateFeedbackController",
    "CONTROLLER_NAMES",
    "OBSERVER_NAMES",
    "DEFAULT_STATE_FEEDBACK_POLES",
    "DEFAULT_LQ_R",
    "DEFAULT_LQ_BANDWIDTH",
    "make_controller",
    "make_observer",
    "STICTION_DEFAULTS",
    "OBSERVER_DEAD_ZONE",
    # also reached through this module: the plugins' builders and the other defaults
    "build_p",
    "build_pv",
    "build_state_feedback",
    "build_derivative",
    "build_luenberger",
    "build_kalman",
    "FRICTION_DEFAULTS",
    "FRICTION_KEYS",
    "KALMAN_BAND_GAIN",
    "OBSERVER_FRICTION",
    "PREDICTED_PAIRS",
    "TRACKING_DIRECTION_SMOOTHING",
    "TRACKING_INTEGRATOR_DEADBAND",
]
