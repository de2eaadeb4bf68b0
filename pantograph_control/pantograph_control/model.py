"""Linear model of one SRV02 joint of the pantograph (report sections 4.1, 4.3, 4.5, 6).

Voltage-to-angle model of each servo (both joints share it, report 4.3)::

    G(s) = K e^{-d s} / (s (tau s + 1))      [rad / V]

with K = 1.53 rad/(V s), tau = 0.0439 s, d = 0.01 s (identified, 4.3).  The state-space
form of report section 6 uses x = [theta, omega] (rad, rad/s)::

    A = [[0, 1], [0, -1/tau]],  B = [[0], [K/tau]],  C = [[1, 0]],  D = 0.

Discretisation at the control period Ts accounts for the one-sample computation delay of the
stack (DESIGN section 3: the command computed at tick k is applied at tick k+1) and, optionally,
the plant's transport delay d, both as extra delay states.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .linear_design import c2d_zoh  # (e^{A h}, int_0^h e^{A s} ds B): one block matrix exponential

if TYPE_CHECKING:  # python-control is imported where it is used (it loads matplotlib, ~30 MB)
    import control as ct

__all__ = [
    "ServoModel",
    "SRV02Parameters",
    "DelayedDiscreteModel",
    "NOMINAL_MODEL",
    "IDENTIFIED_MODEL",
    "delay_split",
    "delayed_zoh",
    "DeadTimePredictor",
]


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {v}")
    return v


@dataclass(frozen=True)
class SRV02Parameters:
    """SRV02 data-sheet parameters used for the nominal model (report 4.1, SI units)."""

    gear_ratio: float = 70.0  # K_g
    gear_efficiency: float = 0.9  # eta_g
    torque_constant: float = 7.68e-3  # k_t, N m / A
    motor_efficiency: float = 0.69  # eta_m
    armature_resistance: float = 2.6  # R_m, ohm
    back_emf_constant: float = 7.68e-3  # k_m, V s / rad
    viscous_damping: float = 0.015  # B_eq, N m s / rad
    inertia: float = 3.59e-3  # J_eq, kg m^2

    @property
    def a_m(self) -> float:
        """A_m = K_g eta_g k_t eta_m / R_m (report 4.1, 0.1284 N m / V)."""
        return (self.gear_ratio * self.gear_efficiency * self.torque_constant
                * self.motor_efficiency / self.armature_resistance)

    @property
    def b_tot(self) -> float:
        """B_tot = B_eq + K_g^2 eta_g k_t eta_m k_m / R_m (report 4.1, 0.084 N m s / rad)."""
        return self.viscous_damping + self.gear_ratio * self.a_m * self.back_emf_constant

    def servo_model(self, delay: float = 0.0) -> "ServoModel":
        """K = A_m / B_tot, tau = J_eq / B_tot (report 4.1)."""
        return ServoModel(gain=self.a_m / self.b_tot, time_constant=self.inertia / self.b_tot,
                          delay=delay)


@dataclass(frozen=True)
class DelayedDiscreteModel:
    """Discrete model x[k+1] = Phi x[k] + Gamma0 u[k-n] + Gamma1 u[k-n-1] (ZOH input, period ts).

    ``n`` whole samples plus a fraction of a sample of input delay (Astrom & Wittenmark,
    *Computer-Controlled Systems*, section 2.3).  ``gamma1`` is zero when the delay is a whole
    number of samples.
    """

    phi: np.ndarray
    gamma0: np.ndarray
    gamma1: np.ndarray
    n_delay: int
    ts: float
    delay: float

    @property
    def fractional(self) -> bool:
        return bool(np.any(self.gamma1 != 0.0))


def delay_split(delay: float, ts: float) -> tuple[int, float]:
    """Split ``delay`` (s) into n whole periods ``ts`` and a remainder 0 <= r < ts (s).

    Remainders within 1e-9 ts of a whole sample are snapped to it (float round-off).
    """
    n = math.floor(delay / ts + 1e-9)
    r = delay - n * ts
    if abs(r) < 1e-9 * ts:
        r = 0.0
    return int(n), max(r, 0.0)


def delayed_zoh(a: np.ndarray, b: np.ndarray, ts: float, delay: float) -> DelayedDiscreteModel:
    """ZOH discretisation of x' = A x + B u(t - delay) at period ``ts``.

    Hand-written because python-control's ``c2d`` has no input delay; the formula is the
    standard one for a delay of n Ts + r (0 <= r < Ts): Gamma0 = int_0^{Ts-r} e^{As} ds B,
    Gamma1 = e^{A (Ts-r)} int_0^r e^{As} ds B.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    ts = _check_positive("ts", ts)
    delay = _check_positive("delay", delay, allow_zero=True)
    n, r = delay_split(delay, ts)
    phi, _ = c2d_zoh(a, b, ts)
    e_rest, g0 = c2d_zoh(a, b, ts - r)
    if r > 0.0:
        _, g_r = c2d_zoh(a, b, r)
        g1 = e_rest @ g_r
    else:
        g1 = np.zeros_like(g0)
    return DelayedDiscreteModel(phi=phi, gamma0=g0, gamma1=g1, n_delay=n, ts=ts, delay=delay)


@dataclass(frozen=True)
class ServoModel:
    """One joint: G(s) = K e^{-d s} / (s (tau s + 1)) (report 4.3).

    gain K in rad/(V s), time_constant tau in s, delay d in s.
    """

    gain: float = 1.53
    time_constant: float = 0.0439
    delay: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", _check_positive("gain", self.gain))
        object.__setattr__(self, "time_constant", _check_positive("time_constant", self.time_constant))
        object.__setattr__(self, "delay", _check_positive("delay", self.delay, allow_zero=True))

    # ------------------------------------------------------------------ construction
    def scaled(self, gain: float = 1.0, time_constant: float = 1.0, delay: float = 1.0) -> "ServoModel":
        """A copy with each parameter multiplied by a factor (report 4.5.4 sweep)."""
        return ServoModel(self.gain * gain, self.time_constant * time_constant, self.delay * delay)

    def without_delay(self) -> "ServoModel":
        return ServoModel(self.gain, self.time_constant, 0.0)

    # ------------------------------------------------------------------ continuous time
    @property
    def pole(self) -> float:
        """The non-zero open-loop pole -1/tau (rad/s; -22.78 for tau = 0.0439, report 4.5.2)."""
        return -1.0 / self.time_constant

    def tf(self) -> ct.TransferFunction:
        """Delay-free position transfer function K / (s (tau s + 1)) [rad/V] (report 4.3)."""
        import control as ct  # lazy (see the imports)
        return ct.tf([self.gain], [self.time_constant, 1.0, 0.0])

    def velocity_tf(self) -> ct.TransferFunction:
        """Delay-free speed transfer function K / (tau s + 1) [rad/s / V] (report 4.1)."""
        import control as ct  # lazy (see the imports)
        return ct.tf([self.gain], [self.time_constant, 1.0])

    def pade(self, order: int = 1) -> ct.TransferFunction:
        """Pade approximation of e^{-d s} of the given order (1 for none when d = 0)."""
        import control as ct  # lazy (see the imports)
        if not isinstance(order, (int, np.integer)) or order < 1:
            raise ValueError(f"pade order must be an integer >= 1, got {order!r}")
        if self.delay == 0.0:
            return ct.tf([1.0], [1.0])
        num, den = ct.pade(self.delay, int(order))
        return ct.tf(num, den)

    def pade_tf(self, order: int = 1) -> ct.TransferFunction:
        """G(s) with the delay replaced by its Pade approximation (report 4.5.2).

        Order 1 with the identified model gives (-1.53 s + 306)/(0.0439 s^3 + 9.78 s^2 + 200 s).
        """
        return self.tf() * self.pade(order)

    def state_space(self) -> ct.StateSpace:
        """(A, B, C, D) with x = [theta, omega] (report 6), delay-free."""
        import control as ct  # lazy (see the imports)
        a, b, c, d = self.matrices()
        return ct.ss(a, b, c, d)

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A (2x2), B (2x1), C (1x2), D (1x1) of report section 6."""
        tau = self.time_constant
        a = np.array([[0.0, 1.0], [0.0, -1.0 / tau]])
        b = np.array([[0.0], [self.gain / tau]])
        c = np.array([[1.0, 0.0]])
        d = np.zeros((1, 1))
        return a, b, c, d

    def augmented_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_a, B_a) with x_a = [theta, omega, xi], xi' = r - y (report 6, integral action; r = 0)."""
        a, b, c, _ = self.matrices()
        aa = np.zeros((3, 3))
        aa[:2, :2] = a
        aa[2, :2] = -c
        ba = np.vstack([b, [[0.0]]])
        return aa, ba

    def mimo_tf(self) -> ct.TransferFunction:
        """H(s) = diag(G, G): both joints, decoupled (report 4.3, 4.5.3)."""
        import control as ct  # lazy (see the imports)
        g = self.tf()
        num = [[g.num[0][0], [0.0]], [[0.0], g.num[0][0]]]
        den = [[g.den[0][0], [1.0]], [[1.0], g.den[0][0]]]
        return ct.tf(num, den)

    # ------------------------------------------------------------------ discrete time
    def discretize(self, ts: float, computation_delay: bool = True,
                   plant_delay: bool = True) -> DelayedDiscreteModel:
        """Phi, Gamma0, Gamma1 for the command sequence u[k] at period ``ts`` (s).

        The input delay is ``ts`` (computation delay: the command computed at tick k is applied
        at k+1) if ``computation_delay``, plus ``self.delay`` if ``plant_delay``.
        """
        a, b, _, _ = self.matrices()
        total = (float(ts) if computation_delay else 0.0) + (self.delay if plant_delay else 0.0)
        return delayed_zoh(a, b, ts, total)

    def discrete_matrices(self, ts: float, computation_delay: bool = True,
                          plant_delay: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of :meth:`discrete_ss` as numpy arrays, without python-control.

        The run-time design check (``controllers._check_discrete``) uses this: python-control
        loads matplotlib (BENCHMARKS.md, memory).  State [theta, omega, u[k-1], ..., u[k-m]],
        input u[k], output theta; with no delay Phi, Gamma are the ZOH ``c2d`` (the same
        expm of the augmented matrix as scipy.signal's ``cont2discrete``).
        """
        dm = self.discretize(ts, computation_delay, plant_delay)
        if dm.n_delay == 0 and not dm.fractional:
            return dm.phi, dm.gamma0, np.array([[1.0, 0.0]]), np.zeros((1, 1))
        # number of past inputs needed: u[k-n] (n >= 1) and u[k-n-1] when fractional
        m = dm.n_delay + (1 if dm.fractional else 0)
        nx = 2 + m
        a = np.zeros((nx, nx))
        b = np.zeros((nx, 1))
        a[:2, :2] = dm.phi
        if dm.n_delay == 0:  # fractional delay below one sample: u[k] and u[k-1]
            b[:2] = dm.gamma0
            a[:2, 2:3] = dm.gamma1
        else:
            a[:2, 2 + dm.n_delay - 1:2 + dm.n_delay] = dm.gamma0
            if dm.fractional:
                a[:2, 2 + dm.n_delay:3 + dm.n_delay] = dm.gamma1
        # shift register: u[k-1] <- u[k], u[k-j] <- u[k-j+1]
        b[2, 0] = 1.0
        for j in range(1, m):
            a[2 + j, 2 + j - 1] = 1.0
        c = np.zeros((1, nx))
        c[0, 0] = 1.0
        return a, b, c, np.zeros((1, 1))

    def discrete_ss(self, ts: float, computation_delay: bool = True,
                    plant_delay: bool = True) -> ct.StateSpace:
        """Discrete state space with the input delay as extra delay states (python-control).

        State [theta, omega, u[k-1], ..., u[k-m]], input the command u[k] computed at tick k,
        output theta.  With no delay this is python-control's ZOH ``c2d``; the matrices are
        :meth:`discrete_matrices`.
        """
        import control as ct  # lazy (see the imports)
        dm = self.discretize(ts, computation_delay, plant_delay)
        if dm.n_delay == 0 and not dm.fractional:
            return ct.c2d(self.state_space(), dm.ts, method="zoh")
        a, b, c, d = self.discrete_matrices(ts, computation_delay, plant_delay)
        return ct.ss(a, b, c, d, dm.ts)


#: Nominal model from the SRV02 data sheet as printed in report 4.1 (K 1.53, tau 0.043, no delay).
NOMINAL_MODEL = ServoModel(gain=1.53, time_constant=0.043, delay=0.0)
#: Identified model of report 4.3.
IDENTIFIED_MODEL = ServoModel()


class DeadTimePredictor:
    """The state of both joints when the next command starts to act on the motors (a Smith
    predictor on the measured voltage history; report 4.3's model).

    The command computed at tick k is applied from tick k+1 (DESIGN section 3) and reaches the
    motor after the plant delay d = n ts + r: over [t_k, t_{k+1+n}) the motor is driven by voltages
    already applied (joint_states ``effort`` of ticks k-n-1 .. k). From the estimate at t_k,
    :meth:`predict` propagates each joint exactly (ZOH, :func:`delayed_zoh`) over those 1 + n ticks:

        x(t_{k+1+n}) = Phi^{n+1} x_k + sum_j M_j u_{k-j},   j = 0 .. n+1

    so that a state-feedback law acts on the state its command will meet, and the loop's delay
    is only the tick of computation: the report's designs were made for the delay-free plant
    (6.1-6.3) and lose their margin to the 10 ms (issue 14: Luenberger + placement 6.2 ms left).
    :attr:`lead` [s] is how far ahead each joint is predicted (the reference is to be read there).
    The voltages are the ones really applied, so a command that came late or not at all is
    accounted for. Pure numpy; ``push`` and ``predict`` are hand-written in Python floats (numpy's
    dispatch dominates on 2-vectors, as in the observers).
    """

    def __init__(self, models, ts: float) -> None:
        ts = _check_positive("ts", ts)
        self.ts = ts
        self._phi, self._m, self._n = [], [], []
        for model, m in zip(models, self._m_arrays(models, ts)):
            a, b, _, _ = model.matrices()
            dm = delayed_zoh(a, b, ts, model.delay)
            n = dm.n_delay
            phi = np.linalg.matrix_power(dm.phi, n + 1)
            self._phi.append(tuple(float(v) for v in phi.ravel()))
            self._m.append((tuple(m[0]), tuple(m[1])))
            self._n.append(n)
        self.lead = tuple((n + 1) * ts for n in self._n)
        #: per joint, the change of the prediction per volt added to every voltage in the window
        #: (an input disturbance estimate, the MPC's): sum of M_j [rad/V, rad/s/V]
        self.input_offset_gain = tuple((float(m[0].sum()), float(m[1].sum())) for m in self._m_arrays(models, ts))
        # applied voltages, newest first (one row more than the prediction reads: the MPC's
        # estimator propagates the tick that just ended from it)
        self._hist = [[0.0, 0.0] for _ in range(max(self._n) + 3)]

    @staticmethod
    def _m_arrays(models, ts: float) -> list[np.ndarray]:
        """Per joint the (2, n + 2) weights M of the voltages u_{k-j}, j = 0 .. n+1."""
        out = []
        for model in models:
            a, b, _, _ = model.matrices()
            dm = delayed_zoh(a, b, ts, model.delay)
            n = dm.n_delay
            m = np.zeros((2, n + 2))
            for i in range(n + 1):  # step i (t_{k+i} -> t_{k+i+1}) is driven by u_{k+i-n}, u_{k+i-n-1}
                power = np.linalg.matrix_power(dm.phi, n - i)
                m[:, n - i] += (power @ dm.gamma0)[:, 0]
                m[:, n - i + 1] += (power @ dm.gamma1)[:, 0]
            out.append(m)
        return out

    @property
    def history(self) -> list[list[float]]:
        """The applied voltages, newest first (rows [A, B], V); read only."""
        return self._hist

    def reset(self, applied=(0.0, 0.0)) -> None:
        """Every voltage in flight ``applied`` (V)."""
        a, b = float(applied[0]), float(applied[1])
        for row in self._hist:
            row[0], row[1] = a, b

    def push(self, applied, ticks: int = 1) -> None:
        """The voltage applied at this tick (V), ``ticks`` driver ticks after the last push (the
        ticks between took the last voltage held: their joint_states were lost)."""
        hist = self._hist
        last = hist[0]
        for _ in range(max(1, int(ticks)) - 1):
            hist.insert(0, [last[0], last[1]])
        hist.insert(0, [float(applied[0]), float(applied[1])])
        del hist[max(self._n) + 3:]

    def predict(self, position, velocity) -> tuple[list[float], list[float]]:
        """(position, velocity) of both joints ``lead`` ahead of the estimate (rad, rad/s)."""
        pos, vel = [0.0, 0.0], [0.0, 0.0]
        hist = self._hist
        for j in range(2):
            p00, p01, p10, p11 = self._phi[j]
            m0, m1 = self._m[j]
            x0, x1 = float(position[j]), float(velocity[j])
            s0 = p00 * x0 + p01 * x1
            s1 = p10 * x0 + p11 * x1
            for i in range(len(m0)):
                u = hist[i][j]
                s0 += m0[i] * u
                s1 += m1[i] * u
            pos[j], vel[j] = s0, s1
        return pos, vel
