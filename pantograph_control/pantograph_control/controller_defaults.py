"""The linear controllers' and observers' names and defaults (report 5.1-5.2, 6.1-6.3).

The state-feedback designs per observer (poles in rad/s, LQ weights, bandwidths in rad/s), the
stiction and friction compensation (V, rad, rad/s) and the observers' friction model, read by the
factories (:mod:`~pantograph_control.law_factories`), the plugins and the configuration.
"""
from __future__ import annotations

import math

from pantograph_common import report

#: Names accepted by :func:`make_controller` and :func:`make_observer`.
CONTROLLER_NAMES: tuple[str, ...] = ("p", "pv", "state_feedback_place", "state_feedback_lq")
OBSERVER_NAMES: tuple[str, ...] = ("derivative", "luenberger", "kalman")

#: Report 6.1.1, 6.2.1, 6.3.1: pole-placement poles (rad/s) per observer.
DEFAULT_STATE_FEEDBACK_POLES: dict[str, tuple[float, float, float]] = {
    "derivative": (-13.0, -15.0, -17.0),
    "luenberger": (-17.0, -40.0, -60.0),
    "kalman": (-17.0, -40.0, -60.0),
}
#: Report 6.1.2, 6.2.2, 6.3.2: LQ input weight R per observer (Q = I3).
DEFAULT_LQ_R: dict[str, float] = {"derivative": 10.0, "luenberger": 1.0, "kalman": 5.0}
#: Stiction handling that :func:`make_controller` applies unless told otherwise (set to 0 to get
#: the report's plain laws): partial dead-zone compensation 0.15 V beyond 0.3 deg of error, and
#: (state feedback) an integrator that holds within 0.3 deg. Tuned on the simulator's friction
#: (0.25 V static, Stribeck), against which the integrating loops otherwise stick-slip about a set
#: point or stop short of it.
STICTION_DEFAULTS: dict[str, float] = {
    "dead_zone": 0.15,
    "dead_zone_threshold": math.radians(0.3),
    "integrator_deadband": math.radians(0.3),
}
#: Integrator deadband while the reference moves (``integrator_deadband_tracking``), per observer
#: [rad]; the deadband (STICTION_DEFAULTS) is for holding a set point, where a stuck joint would
#: otherwise hunt. While a path runs a deadband freezes the integrator at whatever it held when the
#: error last fell below it, a stale offset the position error then balances: on a joint ramp at
#: 0.2 rad/s after the break-away, 1.8 mrad (0.3 mm at the tip) held for the whole line.
#: Luenberger and Kalman: integrated in full (the Kalman observer's band gain, KALMAN_BAND_GAIN,
#: keeps its estimate on a joint stuck in the friction; with ``kalman.band_gain`` false the
#: estimate runs ahead of it and integrating that error adds to the tracking error: give
#: ``integrator_deadband_tracking`` the deadband then); derivative: kept (no friction compensation
#: there).
TRACKING_INTEGRATOR_DEADBAND: dict[str, float | None] = {"derivative": None, "luenberger": 0.0,
                                                         "kalman": 0.0}
#: Velocity [rad/s] over which the friction compensation of a moving reference turns with the
#: reference's direction (:meth:`FrictionCompensation.toward_at`): at the 2 cm circle's reversals
#: (0.2 rad/s^2) 25 ms.
TRACKING_DIRECTION_SMOOTHING = 0.005
#: Static-friction voltage the model-based observers assume by default (report 4.3: 0.25 V).
OBSERVER_DEAD_ZONE = report.DEAD_ZONE_V
#: Friction the model-based observers' prediction takes off the applied voltage by default: the
#: simulator's curve (report 4.2.5: 0.25 V at rest, falling to 0 at 0.1 rad/s), and a joint below
#: ``stiction_velocity`` with a drive inside the dead zone is held (see
#: observer_base._ModelBased._inputs).
OBSERVER_FRICTION: dict[str, float] = {"dead_zone": OBSERVER_DEAD_ZONE,
                                       "friction_stribeck_velocity": report.STRIBECK_VELOCITY,
                                       "stiction_velocity": 0.02}
#: The Kalman observer's second gain on the friction's Stribeck branch
#: (kalman_observer.KalmanObserver ``band_gain``) by default: with the report's single gain (poles
#: near -22.6 rad/s) the friction-aware prediction's error grows on that branch (+64 rad/s), so the
#: estimate runs ahead of a joint stuck at a velocity reversal and the friction feed-forward, which
#: reads the estimated speed, is then too small to break the joint away.
KALMAN_BAND_GAIN = True
#: The state-feedback law + observer pairs that act on the state predicted over the loop's dead
#: time (the controller node's model.DeadTimePredictor, ``delay_compensation``;
#: configuration.uses_prediction). Not LQ + Luenberger: its design keeps PM 38 deg and 18 ms of
#: extra delay margin without it, and the predictor, a linear model fed with the voltage less the
#: friction feed-forward, runs ahead of a joint that sticks at the reversals of a path. Not
#: Kalman: see configuration.uses_prediction.
PREDICTED_PAIRS: frozenset[tuple[str, str]] = frozenset({
    ("state_feedback_place", "derivative"), ("state_feedback_lq", "derivative"),
    ("state_feedback_place", "luenberger")})
#: Report 6.1.2, 6.2.2, 6.3.2 "cutoff frequency" (rad/s), read as the closed-loop bandwidth r -> y
#: the LQ design is tuned to (see
#: :func:`pantograph_control.joint_designs.design_state_feedback_lq`).
#: Derivative: 6 rather than the report's 10 rad/s, because with the 50 rad/s derivative filter
#: and the 11 ms loop delay (10 ms plant + one sample) the 10 rad/s design is unstable
#: (gain margin 0.89); 6 rad/s keeps GM 1.8, PM 30 deg, like the pole-placement design.
#: Kalman: the report's 13 rad/s (a faster design needs its commands on time, which real time
#: does not always give).
DEFAULT_LQ_BANDWIDTH: dict[str, float] = {"derivative": 6.0, "luenberger": 10.0, "kalman": 13.0}
#: configure / ROS name -> FrictionCompensation field (the MPC's names,
#: mpc_runtime.FRICTION_PARAMETERS)
FRICTION_KEYS = {"friction_static": "static_v", "friction_coulomb": "coulomb_v",
                 "friction_stribeck_velocity": "stribeck_velocity",
                 "friction_smoothing": "smoothing_velocity"}
#: Friction feed-forward of the linear controllers by default (with ``feedforward``): the
#: simulator's curve, as the MPC's (0.25 V at rest falling to 0 at 0.1 rad/s;
#: ``friction_static`` 0 = off).
FRICTION_DEFAULTS: dict[str, float] = {"friction_static": report.DEAD_ZONE_V}
