"""Offset-free state and input-disturbance estimator for the MPC (report 4.2.5, 6.3, 7.2).

Pure numpy / scipy, no ROS. Units: rad, rad/s, V, s.

Why: a model-based observer (the report's Kalman filter, 6.3) assumes every volt moves the joint.
At rest the plant's static friction swallows |V| < 0.25 V (4.2.5), so near the target such an
observer believes the joint still creeps towards the reference, the MPC then keeps its command
below the break-away voltage, and the joint stays short: the report's own observation (6.4,
"when we are near convergence we face a problem in state estimation").

The textbook remedy is offset-free MPC (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari
2009): augment the prediction model with a constant input disturbance d (V) and estimate it with
the state, so that x_hat converges to the measured angle and d_hat absorbs whatever the linear
model misses (friction, gain error, load). The MPC then plans the *effective* input u + d_hat
(``MpcController.solve(..., input_disturbance_v=d_hat)``), which is integral action on the
measured angle: a remaining error raises the command until the joint breaks away.

Model per joint, with the MPC's dead time D = c + d (pantograph_common.model's delayed ZOH)::

    x_{k+1} = Phi x_k + Gamma_a (u_{k-m} + d_k) + Gamma_b (u_{k-m-1} + d_k)
    d_{k+1} = d_k + w_d,            y_k = theta_k + v_k

``u`` are the commands the MPC sent (its own delay line), so the estimator's timing is exactly the
MPC's. The gain is the steady-state Kalman gain (``scipy.linalg.solve_discrete_are``); the
measurement noise default is the encoder quantisation variance (resolution^2 / 12).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from pantograph_common import report
from pantograph_common.model import JointModel, PlantModel

__all__ = [
    "OffsetFreeEstimatorConfig",
    "OffsetFreeEstimator",
    "AppliedVoltageEstimator",
    "tick_config",
]


def _pos(name: str, v: Any, *, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    f = float(v)
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise ValueError(
            f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, got {v!r}"
        )
    return f


@dataclass(frozen=True)
class OffsetFreeEstimatorConfig:
    """Model and noise of the offset-free estimator.

    Model per joint as pairs or scalars, as in :class:`~pantograph_control.mpc.MpcConfig`.
    ``q_velocity`` (rad^2/s^2 per sample) and ``q_disturbance`` (V^2 per sample) are the process
    noise variances, ``r_position`` (rad^2) the measurement noise variance (default: the encoder
    quantisation). Faster velocity / disturbance tracking helps a path but makes the stiff MPC
    dither at rest (stick-slip on one encoder count); slower leaves an offset.
    """

    Ts: float = 0.005
    gain: Any = report.GAIN
    tau: Any = report.TIME_CONSTANT
    input_delay_s: Any = report.DELAY
    computation_delay_s: float | None = None  # None = Ts (as MpcConfig)
    q_velocity: float = 3.0e-3
    q_disturbance: float = 1.0e-4
    r_position: float = PlantModel().quantisation_variance

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("Ts", _pos("Ts", self.Ts))
        for name in ("gain", "tau", "input_delay_s"):
            val = getattr(self, name)
            vals = tuple(val) if isinstance(val, (tuple, list, np.ndarray)) else (val, val)
            if len(vals) != 2:
                raise ValueError(f"{name} must be a number or a pair, got {val!r}")
            set_(name, tuple(_pos(name, x, allow_zero=(name == "input_delay_s")) for x in vals))
        c = self.Ts if self.computation_delay_s is None else self.computation_delay_s
        set_("computation_delay_s", _pos("computation_delay_s", c, allow_zero=True))
        for name in ("q_velocity", "q_disturbance", "r_position"):
            set_(name, _pos(name, getattr(self, name)))


class OffsetFreeEstimator:
    """Steady-state Kalman filter on [theta, omega, d] per joint.

    Fed with the measured angles and the commands sent (see module docstring). ``update`` is
    called once per MPC tick.
    """

    def __init__(self, config: OffsetFreeEstimatorConfig | None = None):
        cfg = OffsetFreeEstimatorConfig() if config is None else config
        if not isinstance(cfg, OffsetFreeEstimatorConfig):
            raise ValueError(
                f"config must be an OffsetFreeEstimatorConfig, got {type(cfg).__name__}"
            )
        self.config = cfg
        self._f, self._gu, self._lag, self._gain = [], [], [], []
        for j in range(2):
            dead = cfg.computation_delay_s + cfg.input_delay_s[j]
            dm = JointModel(cfg.gain[j], cfg.tau[j], 0.0).delayed(cfg.Ts, dead)
            phi, ga, gb, m = dm.phi, dm.gamma0, dm.gamma1, dm.n_delay
            f = np.zeros((3, 3))
            f[:2, :2] = phi
            f[:2, 2] = (ga + gb)[:, 0]
            f[2, 2] = 1.0
            h = np.array([[1.0, 0.0, 0.0]])
            q = np.diag([0.0, cfg.q_velocity, cfg.q_disturbance])
            p = solve_discrete_are(f.T, h.T, q, np.array([[cfg.r_position]]))
            k = (p @ h.T / (h @ p @ h.T + cfg.r_position))[:, 0]
            self._f.append(f)
            self._gu.append((ga[:, 0], gb[:, 0]))
            self._lag.append(m)
            self._gain.append(k)
        self._n_hist = max(self._lag) + 2
        self._hist = np.zeros((self._n_hist, 2))  # commands, newest first: u_{k-1}, u_{k-2}, ...
        self._s = np.zeros((2, 3))

    @property
    def gains(self) -> list[np.ndarray]:
        """Steady-state Kalman gain per joint on [theta, omega, d]."""
        return [k.copy() for k in self._gain]

    def reset(self, position: Any = (0.0, 0.0), u_hold: Any = (0.0, 0.0)) -> None:
        """At rest at ``position`` (rad), commands in flight all ``u_hold`` (V), d_hat = 0."""
        p = _vec2("position", position)
        u = _vec2("u_hold", u_hold)
        self._s[:] = 0.0
        self._s[:, 0] = p
        self._hist[:] = u

    def update(self, measured_position: Any, u_prev: Any) -> tuple[np.ndarray, np.ndarray]:
        """Run one tick and return (x (2, 2) rows [theta, omega], d_hat (2,) V).

        ``u_prev`` (V) is the command sent at the previous tick, ``measured_position`` (rad) the
        encoder angles now.
        """
        y = _vec2("measured_position", measured_position)
        u = _vec2("u_prev", u_prev)
        self._hist[1:] = self._hist[:-1].copy()
        self._hist[0] = u
        for j in range(2):
            m = self._lag[j]
            ga, gb = self._gu[j]
            # Input acting over [t_{k-1}, t_k): commands sent at k-1-m and k-2-m.
            s = self._f[j] @ self._s[j]
            s[:2] += ga * self._hist[m, j] + gb * self._hist[m + 1, j]
            s += self._gain[j] * (y[j] - s[0])
            self._s[j] = s
        return self._s[:, :2].copy(), self._s[:, 2].copy()


def _vec2(name: str, v: Any) -> tuple[float, float]:
    """Return ``v`` as two finite floats (ValueError otherwise).

    A (2,) array or a pair of numbers without numpy's dispatch (the per-tick path).
    """
    if (type(v) is np.ndarray and v.shape == (2,) and v.dtype == float) or (
        type(v) in (tuple, list) and len(v) == 2
    ):
        try:
            a, b = float(v[0]), float(v[1])
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numeric, got {v!r}") from None
    else:
        try:
            arr = np.array(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numeric, got {v!r}") from None
        if arr.size != 2:
            raise ValueError(f"{name} must be 2 finite numbers, got {v!r}")
        a, b = float(arr[0]), float(arr[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be 2 finite numbers, got {v!r}")
    return a, b


#: Process noise of the offset-free estimator as densities (OffsetFreeEstimatorConfig's defaults
#: per 5 ms sample over 5 ms): velocity [rad^2/s^3], input disturbance [V^2/s].
Q_VELOCITY_DENSITY = 3.0e-3 / 0.005
Q_DISTURBANCE_DENSITY = 1.0e-4 / 0.005
#: Measurement noise per tick with a quantised reading (the band innovation of
#: AppliedVoltageEstimator): a standard deviation of 0.074 count [rad^2 per count^2]. Smaller (a
#: stiffer correction) follows the plant more closely where the stamps count the ticks exactly
#: (lockstep) but turns a real-time tick counted one off the plant's into a jump of the command.
BAND_R_PER_COUNT2 = 0.0055


def tick_config(gain: Any, tau: Any, input_delay_s: Any, tick: float,
                resolution: float = report.ENCODER_RESOLUTION) -> OffsetFreeEstimatorConfig:
    """Return the estimator's configuration for corrections every driver ``tick`` [s].

    Computation delay one tick; the process noise of :data:`Q_VELOCITY_DENSITY` and
    :data:`Q_DISTURBANCE_DENSITY` over a tick; the measurement noise BAND_R_PER_COUNT2
    resolution^2 [rad^2] for the band innovation of a quantised reading, or with ``resolution`` 0
    the encoder's quantisation variance over 5 ms spread over the tick (the white-noise model's
    tuning at the MPC period).
    """
    tick = _pos("tick", tick)
    resolution = _pos("resolution", resolution, allow_zero=True)
    if resolution > 0.0:
        r = BAND_R_PER_COUNT2 * resolution ** 2
    else:
        r = PlantModel().quantisation_variance * 0.005 / tick
    return OffsetFreeEstimatorConfig(Ts=tick, gain=gain, tau=tau, input_delay_s=input_delay_s,
                                     computation_delay_s=tick,
                                     q_velocity=Q_VELOCITY_DENSITY * tick,
                                     q_disturbance=Q_DISTURBANCE_DENSITY * tick, r_position=r)


class AppliedVoltageEstimator:
    """The offset-free estimator of :class:`OffsetFreeEstimator` on the driver's ticks.

    It is fed with the voltages the driver really applied (joint_states ``effort``) and predicts
    over the dead time. Why: in real time a command reaches the motors one or more ticks late, or
    not at all; an estimator fed with the commands the MPC *sent* then believes a voltage acted
    that did not, and the MPC plans from a wrong state. The applied voltage of every tick is known
    (the driver reports it), and so is every voltage that acts on the motor during the next dead
    time D = c + d (c: one driver tick until the next command is applied, d: the plant's transport
    delay): the MPC can plan from the state predicted at t_k + D with no delay of its own,
    whatever the timing was
    (a Smith predictor with the measured history, exact for the linear model; the prediction is
    :class:`pantograph_control.model.DeadTimePredictor`, whose history this estimator shares).

    Per joint, state [theta, omega, d_hat] (rad, rad/s, V); per driver tick ``tick`` (s)::

        x_{i+1} = Phi x_i + Gamma_a (v_{i-m} + d_hat) + Gamma_b (v_{i-m-1} + d_hat)

    v_i the voltage applied over [t_i, t_{i+1}) (less whatever the caller compensates outside the
    linear model), d = m tick + delta. The correction (:meth:`correct`, every driver tick) is the
    steady-state Kalman gain of ``config``, whose period ``config.Ts`` is the tick
    (:func:`tick_config` gives it). The per-tick propagation is hand-written in Python floats
    (numpy's dispatch would dominate it on these 3-vectors).

    Quantised encoder (``resolution`` [rad] > 0, one count): a reading y says that the angle lies
    within y +/- resolution / 2 (the simulator rounds to the nearest count), not that it equals y.
    The innovation is the distance by which the predicted angle lies outside that band (0 inside
    it): while the joint moves, the band's edge moves past the angle exactly when a count arrives,
    so the corrections carry the edge's timing instead of a sawtooth of +/- half a count, which
    the MPC's stiff position and velocity gains would turn into a command chattering at the count
    rate. ``resolution`` 0: the reading is taken as the angle (white noise ``r_position``).
    """

    def __init__(self, config: OffsetFreeEstimatorConfig, tick: float, resolution: float = 0.0):
        from .model import DeadTimePredictor, ServoModel

        self.config = config
        self.tick = _pos("tick", tick)
        if abs(config.Ts - self.tick) > 1e-12 * self.tick:
            raise ValueError(f"config.Ts ({config.Ts} s) must be the tick ({self.tick} s):"
                             " the correction runs every tick")
        self.resolution = _pos("resolution", resolution, allow_zero=True)
        self._half_band = 0.5 * self.resolution
        self._gain = [tuple(float(v) for v in k) for k in OffsetFreeEstimator(config).gains]
        models = [
            ServoModel(config.gain[j], config.tau[j], config.input_delay_s[j]) for j in range(2)
        ]
        self.predictor = DeadTimePredictor(models, self.tick)
        self._coef, self._lag, self._delta = [], [], []
        for j in range(2):
            dm = models[j].delayed(self.tick, config.input_delay_s[j])
            phi, ga, gb, m, delta = dm.phi, dm.gamma0, dm.gamma1, dm.n_delay, dm.remainder
            g = (ga + gb)[:, 0]
            self._coef.append((float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]),
                               float(phi[1, 1]), float(g[0]), float(g[1]), float(ga[0, 0]),
                               float(ga[1, 0]), float(gb[0, 0]), float(gb[1, 0])))
            self._lag.append(m)
            self._delta.append(delta)
        self._s = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]

    @property
    def prediction_ticks(self) -> tuple[int, int]:
        """Driver ticks from t_k to the first instant the next command can act on each motor.

        Less the sub-tick rest ``delay_rest`` (1 + m: the tick until the command is applied, then
        the whole ticks of the plant delay).
        """
        return (1 + self._lag[0], 1 + self._lag[1])

    @property
    def delay_rest(self) -> tuple[float, float]:
        """The plant delay's part below one tick per joint [s] (0 for a delay of whole ticks)."""
        return (self._delta[0], self._delta[1])

    @property
    def disturbance(self) -> np.ndarray:
        """d_hat (2,) [V]."""
        return np.array([self._s[0][2], self._s[1][2]])

    @property
    def state(self) -> np.ndarray:
        """(2, 2) rows [theta, omega] at the last tick (rad, rad/s)."""
        return np.array([self._s[0][:2], self._s[1][:2]])

    def reset(self, position: Any, velocity: Any = (0.0, 0.0), applied: Any = (0.0, 0.0)) -> None:
        """Restart at ``position``, ``velocity`` (rad, rad/s), with d_hat = 0.

        Every voltage in flight, and the voltage applied at this tick, is ``applied`` (V).
        """
        p = _vec2("position", position)
        v = _vec2("velocity", velocity)
        u = _vec2("applied", applied)
        self._s = [[float(p[0]), float(v[0]), 0.0], [float(p[1]), float(v[1]), 0.0]]
        self.predictor.reset(u)

    def advance(self, held: Any, applied: Any, ticks: int = 1) -> None:
        """Propagate to this tick, ``ticks`` driver ticks after the last.

        Their voltages are ``held`` (V, the last one known: the joint_states between were lost);
        ``applied`` (V) is taken as the voltage applied at this tick.
        """
        h = _vec2("held", held)
        u = _vec2("applied", applied)
        hist = self.predictor.history
        for i in range(max(1, int(ticks))):
            self.predictor.push(u if i == max(1, int(ticks)) - 1 else h)
            for j in range(2):
                # the interval that just ended was driven by v_{i-1-m} (and v_{i-2-m})
                m = self._lag[j]
                p00, p01, p10, p11, g0, g1, a0, a1, b0, b1 = self._coef[j]
                s = self._s[j]
                ua, ub = hist[m + 1][j], hist[m + 2][j]
                th, om, dh = s
                s[0] = p00 * th + p01 * om + g0 * dh + a0 * ua + b0 * ub
                s[1] = p10 * th + p11 * om + g1 * dh + a1 * ua + b1 * ub

    def correct(self, measured_position: Any) -> None:
        """Correct the estimate with the encoder angles of this tick (rad).

        With ``resolution`` the innovation is the predicted angle's distance outside the reading's
        band (class docstring).
        """
        y = _vec2("measured_position", measured_position)
        half = self._half_band
        for j in range(2):
            s, k = self._s[j], self._gain[j]
            e = float(y[j]) - s[0]
            if half > 0.0:
                e = e - half if e > half else (e + half if e < -half else 0.0)
            s[0] += k[0] * e
            s[1] += k[1] * e
            s[2] += k[2] * e

    def predict(self) -> np.ndarray:
        """Return (2, 2) rows [theta, omega] predicted ``prediction_ticks`` ahead.

        The state the next command starts to act on, from the voltages already applied (this
        tick's included) and d_hat. Changes nothing.
        """
        s = self._s
        pos, vel = self.predictor.predict((s[0][0], s[1][0]), (s[0][1], s[1][1]))
        gain = self.predictor.input_offset_gain
        return np.array(
            [[pos[j] + gain[j][0] * s[j][2], vel[j] + gain[j][1] * s[j][2]] for j in range(2)]
        )
