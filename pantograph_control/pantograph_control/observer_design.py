"""Observer designs for one joint (report 6.2, 6.3; DESIGN section 5).

Luenberger by pole placement or LQ, and the steady-state Kalman filter. Gains L act as x_hat' = A
x_hat + B u + L (y - C x_hat); continuous time, x = [theta, omega].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np


from . import design_numerics as ld
from .model import ServoModel
from .design_checks import (DesignError, _finite, _model, _poles_json, _require_stable, _sorted,
                            _weight_matrix,
                            check_poles, gain_pair)

# No python-control, scipy.signal or scipy.optimize here (the joint_designs docstring):
# importing this module and designing stay light.

__all__ = ["ObserverDesign", "design_kalman", "design_luenberger_lq", "design_luenberger_place",
           "observer_from_gain"]


@dataclass(frozen=True)
class ObserverDesign:
    """Continuous observer gain L (2,) for x_hat' = A x_hat + B u + L (y - C x_hat).

    poles: eig(A - L C); method 'acker' | 'place' | 'lq' | 'kalman' | 'given';
    q, r: the LQ / noise weights (None for pole placement).
    """

    gain: np.ndarray
    poles: np.ndarray
    method: str
    q: np.ndarray | None = None
    r: float | None = None
    name: str = "observer"

    def as_dict(self) -> dict:
        return {"type": self.name, "method": self.method, "gain": self.gain.tolist(),
                "poles": _poles_json(self.poles),
                "q": None if self.q is None else np.asarray(self.q).tolist(), "r": self.r}


def observer_from_gain(gain: Sequence[float], model: ServoModel | None = None,
                       method: str = "given",
                       q: np.ndarray | None = None, r: float | None = None,
                       name: str = "luenberger") -> ObserverDesign:
    m = _model(model)
    lg = gain_pair("observer gain", gain)
    a, _b, c, _d = m.matrices()
    poles = _sorted(np.linalg.eigvals(a - lg.reshape(2, 1) @ c))
    _require_stable(poles, f"{name} observer ({method})")
    return ObserverDesign(gain=lg, poles=poles, method=method, q=q, r=r, name=name)


def design_luenberger_place(poles: Sequence[complex] = (-400.0, -100.0),
                            model: ServoModel | None = None,
                            method: str = "acker") -> ObserverDesign:
    """Luenberger observer by pole placement on (A', C') (report 6.2.1).

    (-400, -100) -> L = [477.22, 29129.4] with the identified tau of 4.3 (report: [477.21, 29127]).
    """
    m = _model(model)
    p = check_poles(poles, 2, "Luenberger observer poles")
    if method not in ("acker", "place"):
        raise DesignError(f"pole placement method must be 'acker' or 'place', got {method!r}")
    a, _b, c, _d = m.matrices()
    try:
        k = ld.acker(a.T, c.T, p) if method == "acker" else ld.place(a.T, c.T, p)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Luenberger pole placement failed: {exc}") from None
    return observer_from_gain(np.asarray(k, dtype=float).ravel(), m, method=method)


def _weights(q: Any, r: Any, q_name: str, r_name: str, r_rule: str) -> tuple[np.ndarray, float]:
    """Return the 2x2 weight Q and the weight R > 0 of an observer design, or DesignError."""
    r = _finite(r_name, r)
    if r <= 0:
        raise DesignError(f"{r_rule}, got {r}")
    return _weight_matrix(q, 2, q_name), r


def design_luenberger_lq(q: Any = 50.0, r: float = 1.0,
                         model: ServoModel | None = None) -> ObserverDesign:
    """Luenberger gain by LQ duality: L' = lqr(A', C', Q, R) (report 6.2.2: Q = 50 I, R = 1).

    Note: with the report's stated weights this gives L = [7.076, 0.0368] (observer poles -7.08,
    -22.78); the report prints L = [854.9463, 10.7643], which no Q = 50 I / R = 1 combination on
    this model reproduces, so the runtime default Luenberger observer is the pole-placement one.
    """
    m = _model(model)
    qm, r = _weights(q, r, "observer LQ weight Q", "observer LQ weight R",
                     "observer LQ weight R must be > 0")
    a, _b, c, _d = m.matrices()
    try:
        k = ld.lqr(a.T, c.T, qm, np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Luenberger LQ design failed: {exc}") from None
    return observer_from_gain(np.asarray(k, dtype=float).ravel(), m, method="lq", q=qm, r=r)


def design_kalman(q: Any = 50.0, r: float = 0.1,
                  model: ServoModel | None = None) -> ObserverDesign:
    """Return the continuous (Kalman-Bucy) gain with process noise Q and sensor noise R.

    Report 6.3; Q on both states.

    Q = 50 I2, R = 0.1 give L = [22.37, 0.2430] (poles -22.58 +/- 0.45j).  The runtime
    :class:`~pantograph_control.observers.KalmanObserver` uses the discrete filter (filterpy).
    """
    m = _model(model)
    qm, r = _weights(q, r, "Kalman Q", "Kalman R", "Kalman measurement noise R must be > 0 rad^2")
    a, _b, c, _d = m.matrices()
    try:
        lg = ld.lqe(a, np.eye(2), c, qm, np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Kalman design failed: {exc}") from None
    return observer_from_gain(np.asarray(lg, dtype=float).ravel(), m, method="kalman", q=qm, r=r,
                              name="kalman")

