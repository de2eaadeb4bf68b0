"""The Kalman observer (report 6.3).

The Kalman filter on the delayed discrete model of each joint (rad, rad/s, V), with a
steady-state fixed-gain form and filterpy's propagated one.

The propagated filter (``steady_state=False``) imports filterpy when it is built; the
steady-state design uses scipy.linalg only.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg

from .joint_designs import DesignError, design_number
from .law_common import _load2, _want_compiled, positive_number
from .model import ServoModel
from .observer_base import ObserverOutput, _interleave, _ModelBased

__all__ = ["KalmanObserver"]


class KalmanObserver(_ModelBased):
    """Kalman filter (filterpy ``KalmanFilter``) on the delayed discrete model (report 6.3).

    Noise mapping (``noise='continuous'``, default): the report's Q = 50 I2 and R = 0.1 are read
    as the continuous process-noise intensity (on both states) and measurement-noise intensity
    of its continuous Kalman filter, and sampled as Q_d = int_0^ts e^{A s} Q e^{A' s} ds
    (Van Loan) and R_d = R / ts, so the discrete filter reproduces the continuous design's
    bandwidth (poles near -22.6 +/- 0.45j rad/s) at any rate.  With ``noise='discrete'`` Q and R
    are used as per-sample covariances (rad^2, rad^2/s^2).

    The initial covariance is the steady-state posterior (discrete Riccati equation), so the gain
    starts at its steady-state value.  ``steady_state=True`` keeps that gain fixed (a
    Luenberger-type update, no covariance propagation: faster, and filterpy is not imported
    until ``kf`` is read); otherwise filterpy propagates P.
    ``dead_zone`` (V) / ``stiction_velocity`` (rad/s): see :meth:`_ModelBased._inputs`.

    ``band_gain`` (steady-state form with the friction model, ``friction_stribeck_velocity`` > 0):
    a second steady-state gain, for the model linearised on the friction's Stribeck branch, used
    for a joint whose estimated speed is below ``band_velocity`` [rad/s] (default 1.5 times the
    Stribeck velocity: the band and a margin for the estimate's own error) -- the report's Q and R
    on the model the filter predicts with there, as an extended Kalman filter would linearise it.
    On that branch friction falls with speed (slope (static - Coulomb) / Stribeck velocity, 2.5 V
    s/rad), so tau omega' = K (u - V_f(omega)) - omega has the pole (K slope - 1) / tau (+64 rad/s
    with report 4.3's model): an estimation error grows there faster than the report's gain
    (poles near -22.6 rad/s) corrects it, and the estimate runs away from a joint that sticks.
    """

    name = "kalman"

    def __init__(self, ts: float, model: ServoModel | Sequence[ServoModel] | None = None,
                 q: float | Sequence[float] | np.ndarray = 50.0, r: float = 0.1,
                 noise: str = "continuous", steady_state: bool = False,
                 delay_compensation: bool = True, dead_zone: float = 0.0,
                 stiction_velocity: float = 0.2, friction_stribeck_velocity: float = 0.0,
                 band_gain: bool = False, band_velocity: float | None = None,
                 compiled: bool | None = None) -> None:
        super().__init__(model, ts, delay_compensation, dead_zone, stiction_velocity,
                         friction_stribeck_velocity)
        if not isinstance(band_gain, (bool, np.bool_)):
            raise DesignError(f"Kalman band_gain must be true or false, got {band_gain!r}")
        if noise not in ("continuous", "discrete"):
            raise DesignError("Kalman noise mapping must be 'continuous' or 'discrete', "
                              f"got {noise!r}")
        qc = _weight2(q, "Kalman Q")
        r = positive_number("Kalman R", r, DesignError, shown=lambda v: str(float(v)))
        self.q, self.r, self.noise, self.steady_state = qc, r, noise, bool(steady_state)
        qds = []
        for m in self.models:
            a, _b, _c, _d = m.matrices()
            qds.append(_van_loan_q(a, qc, self.ts) if noise == "continuous" else qc)
        rd = r / self.ts if noise == "continuous" else r
        self.q_discrete = _interleave(qds)
        self.r_discrete = rd * np.eye(2)
        # steady-state prior covariance and gain per joint (scipy DARE on the dual problem)
        p_prior = []
        p_post = []
        ms = []
        for dm, qd in zip(self.discrete, qds):
            c = np.array([[1.0, 0.0]])
            p = scipy.linalg.solve_discrete_are(dm.phi.T, c.T, qd, np.array([[rd]]))
            m_j = p @ c.T / (c @ p @ c.T + rd)
            p_prior.append(p)
            p_post.append((np.eye(2) - m_j @ c) @ p)
            ms.append(m_j)
        self.p_prior = _interleave(p_prior)
        self.p_post = _interleave(p_post)
        self.m4 = _interleave(ms)
        self.gain_discrete = np.hstack(ms)
        self._m_f = tuple((float(m[0, 0]), float(m[1, 0])) for m in ms)
        self.band_gain = bool(band_gain)
        self.gain_band = None  # (2 states, 2 joints) with band_gain
        if self.band_gain:  # (band_velocity is not used without it)
            self._design_band_gain(qc, rd, band_velocity)
        self._kf = None
        if not self.steady_state:
            self._kf = self._make_filter()
        self._u = np.zeros((4, 1))
        self._z = np.zeros((2, 1))
        # the compiled kernel runs the fixed-gain update (steady_state); filterpy's propagation
        # stays Python
        if self.steady_state and _want_compiled(compiled):
            self._attach_core()

    def _design_band_gain(self, qc: np.ndarray, rd: float, band_velocity: float | None) -> None:
        """Design the steady-state gain of the model linearised on the Stribeck branch.

        See the class docstring.
        """
        fr = self.friction
        if not self.steady_state:
            raise DesignError("Kalman band_gain needs steady_state (a fixed-gain update)")
        if fr is None or fr.stribeck_velocity <= 0.0:
            raise DesignError("Kalman band_gain needs the friction model (dead_zone > 0 and "
                              "friction_stribeck_velocity > 0)")
        bv = design_number("Kalman band_velocity [rad/s]",
                           1.5 * fr.stribeck_velocity if band_velocity is None else band_velocity,
                           lo=0.0, lo_open=True)
        from pantograph_common.model import zoh

        slope = (fr.static_v - fr.coulomb_v) / fr.stribeck_velocity  # -dV_f/d|omega| [V s/rad]
        c = np.array([[1.0, 0.0]])
        ms = []
        for m in self.models:
            a, b, _c, _d = m.matrices()
            a_band = np.array(a, dtype=float)
            a_band[1, 1] = (m.gain * slope - 1.0) / m.time_constant
            phi_band, _ = zoh(a_band, np.asarray(b, float), self.ts)
            qd = _van_loan_q(a_band, qc, self.ts) if self.noise == "continuous" else qc
            p = scipy.linalg.solve_discrete_are(phi_band.T, c.T, qd, np.array([[rd]]))
            ms.append(p @ c.T / (c @ p @ c.T + rd))
        self.gain_band = np.hstack(ms)
        self._mb_f = tuple((float(m_j[0, 0]), float(m_j[1, 0])) for m_j in ms)
        self.band_velocity = bv

    def _make_filter(self):
        """Filterpy's KalmanFilter on the interleaved 4-state model, at the steady-state P."""
        from filterpy.kalman import KalmanFilter  # lazy: only the propagated filter needs it

        h = np.zeros((2, 4))
        h[0, 0] = h[1, 1] = 1.0
        kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=4)
        kf.F = self.phi.copy()
        kf.B = np.hstack([self.gamma0, self.gamma1])
        kf.H = h
        kf.Q = self.q_discrete.copy()
        kf.R = self.r_discrete.copy()
        kf.P = self.p_post.copy()
        kf.x = self._x.reshape(4, 1).copy()
        return kf

    @property
    def kf(self):
        """The filterpy ``KalmanFilter``.

        Built on first use when ``steady_state`` (it is not stepped then).
        """
        if self._kf is None:
            self._kf = self._make_filter()
        return self._kf

    def _reset_extra(self) -> None:
        if self._kf is not None:
            self._kf.x = self._x.reshape(4, 1).copy()
            self._kf.P = self.p_post.copy()

    def update(self, measured_position: Sequence[float],
               applied_voltage: Sequence[float]) -> ObserverOutput:
        y0, y1, u0, u1 = _load2(self._in, measured_position, applied_voltage)
        if self.steady_state:
            return self._fixed_gain_update(y0, y1, u0, u1, self._m_f)
        x = self._x
        a0, b0, a1, b1 = self._inputs(float(x[2]), float(x[3]))
        uu, zz = self._u, self._z
        uu[0, 0] = a0
        uu[1, 0] = b0
        uu[2, 0] = a1
        uu[3, 0] = b1
        zz[0, 0] = y0
        zz[1, 0] = y1
        kf = self._kf
        kf.predict(u=uu)
        kf.update(zz)
        x[:] = kf.x[:, 0]
        self.output.innovation[:] = kf.y[:, 0]
        self.delay_line.push(u0, u1)
        return self.output

    @property
    def covariance(self) -> np.ndarray:
        """Posterior covariance (4x4, order [theta_A, theta_B, omega_A, omega_B])."""
        return self.kf.P if not self.steady_state else self.p_post


def _weight2(q, what: str) -> np.ndarray:
    try:
        qa = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be numeric, got {q!r}") from None
    if qa.ndim == 0:
        qa = qa * np.eye(2)
    elif qa.ndim == 1 and qa.size == 2:
        qa = np.diag(qa)
    if qa.shape != (2, 2) or not np.isfinite(qa).all() or not np.allclose(qa, qa.T):
        raise DesignError(f"{what} must be a scalar, 2 diagonal entries or a symmetric 2x2 matrix")
    if np.min(np.linalg.eigvalsh(qa)) < 0:
        raise DesignError(f"{what} must be positive semi-definite")
    return qa


def _van_loan_q(a: np.ndarray, qc: np.ndarray, ts: float) -> np.ndarray:
    """Q_d = int_0^ts e^{A s} Qc e^{A' s} ds by Van Loan's block exponential."""
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = qc
    m[n:, n:] = a.T
    e = scipy.linalg.expm(m * ts)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return 0.5 * (qd + qd.T)
