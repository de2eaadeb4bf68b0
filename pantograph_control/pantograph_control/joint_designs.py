"""Controller and observer designs for one joint (report 5.1, 5.2, 6.1-6.3; DESIGN section 5).

P and PV (:mod:`.pv_design`), state feedback (:mod:`.state_feedback_design`), observers
(:mod:`.observer_design`), their shared checks (:mod:`.design_checks`), re-exported here, and the
values the report prints (:data:`REPORT`).

All designs are continuous-time, on the delay-free model x = [theta, omega] (as in the report);
the discrete runtime cores (``observers``, ``controllers``) discretise them at the control rate.

Numerics: these designs run in the controller node at start-up and on every run-time
``configure``, so they use :mod:`.design_numerics` (numpy + scipy.linalg: Ackermann / the
eigenvector ``place``, the Riccati ``lqr`` / ``lqe``, the polynomial margins, Brent's root
search) and never import python-control (it loads matplotlib and scipy.signal) or
scipy.optimize.  python-control stays the reference: the python-control loops and
``stability_margins`` of :mod:`.loop_analysis`, and test_design_numerics.py checks these designs
against ``acker`` / ``place`` / ``lqr`` / ``lqe`` / ``stability_margins`` (gains 1e-9 relative).

Sign conventions (report 6): the state feedback is u = -Kx x - Ki xi with xi' = r - y, so Ki < 0
(the report prints Ki = -95.1167 for poles (-13, -15, -17)).  Observer gains L act as
x_hat' = A x_hat + B u + L (y - C x_hat).

Every design returns a frozen dataclass; a design that would be unstable or whose specification
is invalid raises :class:`DesignError` (a ``ValueError``) naming the problem.

Units: rad, rad/s, V, s; gains in V/rad and V s/rad; poles in rad/s.
"""
from __future__ import annotations

import math
from typing import Any

from .design_checks import DesignError, check_poles, design_number
from .observer_design import (ObserverDesign, design_kalman, design_luenberger_lq,
                              design_luenberger_place,
                              observer_from_gain)
from .pv_design import (PDesign, PVDesign, design_p, design_pv, pv_from_gains,
                        second_order_from_spec)
from .state_feedback_design import (StateFeedbackDesign, alpha_cache_file, closed_loop_bandwidth,
                                    design_state_feedback_lq, design_state_feedback_place,
                                    state_feedback_from_gains)

__all__ = [
    "DesignError",
    "PDesign",
    "PVDesign",
    "StateFeedbackDesign",
    "ObserverDesign",
    "REPORT",
    "second_order_from_spec",
    "design_p",
    "design_pv",
    "pv_from_gains",
    "design_state_feedback_place",
    "design_state_feedback_lq",
    "closed_loop_bandwidth",
    "state_feedback_from_gains",
    "design_luenberger_place",
    "design_luenberger_lq",
    "design_kalman",
    "observer_from_gain",
    "check_poles",
    "design_number",
    "alpha_cache_file",
]


#: Values printed in the report, for side-by-side tables (DESIGN section 5).
REPORT: dict[str, dict[str, Any]] = {
    "model": {"pole": -22.77, "pm": 86.166, "w_pm": 1.53, "gm": math.inf},
    "pade1": {"pm": 85.292, "gm": 68.88, "w_pm": 1.53},
    "sweep": {"pm": 82.67, "gm": 44.08},
    "pv": {"kp": 15.5, "kv": 0.535, "poles": (complex(-20.7, 10.5), complex(-20.7, -10.5)),
           "pm": 73.2, "gm": math.inf, "zeta": None, "wn": None},
    "pv_sensitivity": {"S(0.5)": 0.04, "T(50)": 0.18},
    "sf_place_derivative": {"kx": (19.2522, 0.6374), "ki": -95.1167,
                            "poles": (-13.0, -15.0, -17.0)},
    "sf_place_luenberger": {"kx": (117.6362, 2.7032), "ki": -1170.7,
                            "poles": (-17.0, -40.0, -60.0)},
    "luenberger_place": {"gain": (477.21, 29127.0), "poles": (-400.0, -100.0)},
    "luenberger_lq": {"gain": (854.9463, 10.7643)},
}
