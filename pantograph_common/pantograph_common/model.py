"""The plant model of the pantograph's two SRV02 joints (report 4.1-4.5, 6), written once.

Pure numpy (scipy.linalg for the matrix exponential and python-control for the analysis methods
are imported where they are used), no ROS.
Units: rad, rad/s, V, s.

Each joint (:class:`JointModel`) is the identified voltage-to-angle model of report 4.3 with the
bench's non-linearities::

    G(s) = K e^{-d s} / (s (tau s + 1))            [rad / V]
    x = [theta, omega]:  A = [[0, 1], [0, -1/tau]],  B = [[0], [K/tau]],  C = [[1, 0]],  D = 0

plus the friction curve (a dead zone at rest falling along a Stribeck branch to a Coulomb level,
4.2.5), a gain asymmetry (4.4.2) and the amplifier limit (4.3). :class:`PlantModel` holds the two
joints and the encoder (4.1). The simulator integrates the friction; the designs, observers and
the MPC use the linear part through the one discretisation here:

* :func:`zoh`: (e^{A h}, int_0^h e^{A s} ds B), one block matrix exponential (Van Loan; the
  formula of scipy.signal's ``cont2discrete(method='zoh')``, without importing scipy.signal);
* :func:`split_delay`: a dead time D = n ts + r, 0 <= r < ts, snapped to a whole sample within
  1e-9 of one;
* :func:`delayed_zoh`: x[k+1] = Phi x[k] + Gamma0 u[k-n] + Gamma1 u[k-n-1] with
  Gamma0 = int_0^{ts-r} e^{As} ds B, Gamma1 = e^{A (ts-r)} int_0^r e^{As} ds B (modified
  z-transform, Astrom & Wittenmark, *Computer-Controlled Systems*, 2.3);
* :meth:`DelayedDiscreteModel.delay_states`: the same as a delay-free LTI system
  z[k+1] = A z[k] + B u[k] with z = [theta, omega, u[k-1], ..., u[k-m]].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from . import report

if TYPE_CHECKING:  # python-control is imported where it is used (it loads matplotlib, ~30 MB)
    import control as ct

__all__ = [
    "check_real",
    "state_matrices",
    "zoh",
    "split_delay",
    "DelayedDiscreteModel",
    "DelayStateModel",
    "delayed_zoh",
    "JointModel",
    "PlantModel",
    "IDENTIFIED",
    "NOMINAL",
]

#: Relative tolerance (in samples) within which a dead time counts as a whole number of samples.
DELAY_TOLERANCE = 1e-9


def check_real(name: str, value: Any, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``name``.

    Bools and strings are refused.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {v!r}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be {'<' if high_open else '<='} {high}, got {v!r}")
    return v


# ------------------------------------------------------------------------------ discretisation
def state_matrices(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of x' = A x + B u as float arrays (B as columns), or ValueError.

    A square, B with as many rows, both finite.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"A must be square, got shape {a.shape}")
    b = np.asarray(b, dtype=float)
    if b.ndim < 2:
        b = b.reshape(a.shape[0], -1)
    if b.shape[0] != a.shape[0]:
        raise ValueError(f"B must have {a.shape[0]} rows, got shape {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("A and B must be finite")
    return a, b


def zoh(a, b, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) = (e^{A h}, int_0^h e^{A s} ds B) of x' = A x + B u held over ``h`` [s].

    expm([[A, B], [0, 0]] h) (Van Loan), as scipy.signal's ``cont2discrete(method='zoh')``.
    """
    a, b = state_matrices(a, b)
    if not (isinstance(h, (int, float, np.integer, np.floating)) and math.isfinite(h) and h > 0):
        raise ValueError(f"ts must be > 0 s, got {h!r}")
    n, m = b.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a * h
    blk[:n, n:] = b * h
    # lazy: ~0.3 s and ~15 MB, which the simulator with varying tau never needs
    import scipy.linalg

    e = scipy.linalg.expm(blk)
    return e[:n, :n], e[:n, n:]


def split_delay(delay: float, ts: float) -> tuple[int, float]:
    """Split ``delay`` [s] into n whole periods ``ts`` and a fraction 0 <= f < 1 of one.

    The remainder is f ts [s]. A delay within 1e-9 (relative, in samples) of a whole number of
    samples is that number (float round-off: 0.011 / 0.001 = 10.999999999999998).
    """
    ratio = delay / ts
    n = round(ratio)
    if abs(ratio - n) <= DELAY_TOLERANCE * max(1.0, ratio):
        return int(n), 0.0
    n = math.floor(ratio)
    return int(n), ratio - n


@dataclass(frozen=True)
class DelayStateModel:
    """z[k+1] = a z[k] + b u[k] with z = [theta, omega, u[k-1], ..., u[k-n_buffer]].

    ``delay_samples`` n and ``delay_fraction_s`` r [s] split the dead time; u[k] first reaches
    theta at step ``first_influenced_step`` = n + 1.
    """

    a: np.ndarray
    b: np.ndarray
    n_buffer: int
    delay_samples: int
    delay_fraction_s: float
    first_influenced_step: int

    @property
    def nz(self) -> int:
        """State dimension 2 + n_buffer."""
        return 2 + self.n_buffer


@dataclass(frozen=True)
class DelayedDiscreteModel:
    """x[k+1] = Phi x[k] + Gamma0 u[k-n] + Gamma1 u[k-n-1] (ZOH input, period ts [s]).

    ``n_delay`` whole samples plus ``remainder`` [s] of input delay ``delay`` [s]; ``gamma1`` is
    zero when the delay is a whole number of samples.
    """

    phi: np.ndarray
    gamma0: np.ndarray
    gamma1: np.ndarray
    n_delay: int
    ts: float
    delay: float
    remainder: float = 0.0

    @property
    def fractional(self) -> bool:
        """Whether the delay has a fraction of a sample (``gamma1`` not zero)."""
        return bool(np.any(self.gamma1 != 0.0))

    def delay_states(self, min_buffer: int = 0) -> DelayStateModel:
        """Return the delay-free form z[k+1] = A z[k] + B u[k].

        z = [theta, omega, u[k-1], .., u[k-m]].

        m = n + 1 with a fraction, n without; at least ``min_buffer`` (the MPC keeps u[k-1] for
        its input-rate weight even without delay).
        """
        n = self.n_delay
        n_buf = max(int(min_buffer), n + (1 if self.fractional else 0))
        nz = 2 + n_buf
        a = np.zeros((nz, nz))
        b = np.zeros((nz, 1))
        a[:2, :2] = self.phi
        for coeff, lag in ((self.gamma0, n), (self.gamma1, n + 1)):
            if not np.any(coeff):
                continue
            if lag == 0:
                b[:2, :] += coeff
            else:
                a[:2, 2 + lag - 1:2 + lag] += coeff
        if n_buf:  # shift register: u[k-1] <- u[k], u[k-i] <- u[k-i+1]
            b[2, 0] = 1.0
            for i in range(1, n_buf):
                a[2 + i, 2 + i - 1] = 1.0
        return DelayStateModel(a, b, n_buf, n, self.remainder, n + 1)


def delayed_zoh(a, b, ts: float, delay: float) -> DelayedDiscreteModel:
    """ZOH discretisation of x' = A x + B u(t - delay) at period ``ts`` [s] (module docstring).

    Hand-written because python-control's and scipy's ``c2d`` have no input delay.
    """
    ts = check_real("ts", ts, low=0.0, low_open=True)
    delay = check_real("delay", delay, low=0.0)
    n, f = split_delay(delay, ts)
    r = f * ts
    phi, _ = zoh(a, b, ts)
    e_rest, g0 = zoh(a, b, ts - r)
    if r > 0.0:
        g1 = e_rest @ zoh(a, b, r)[1]
    else:
        g1 = np.zeros_like(g0)
    return DelayedDiscreteModel(phi=phi, gamma0=g0, gamma1=g1, n_delay=n, ts=ts, delay=delay,
                                remainder=r)


# ------------------------------------------------------------------------------ the joint model
@dataclass(frozen=True)
class JointModel:
    """One SRV02 joint: G(s) = K e^{-d s} / (s (tau s + 1)) and the bench's non-linearities.

    Defaults are the final identified model of report 4.3 with the bench's friction and limit.

    Attributes:
        gain: K [rad/(V s)] (4.3).
        time_constant: tau [s] (4.3).
        delay: input delay d [s] (4.2.2-4.3), 0 <= d <= 10.
        dead_zone: static friction at rest as a voltage [V]: from rest the motor starts only if
            |V| > dead_zone (4.2.5). 0 disables all friction.
        voltage_limit: amplifier saturation |V| <= voltage_limit [V] (4.3).
        asymmetry: K (1 + asymmetry) for V > 0, K (1 - asymmetry) for V < 0 (4.4.2), in (-1, 1).
        coulomb_voltage: kinetic friction at speed as a voltage [V], 0 <= it <= dead_zone.
        stribeck_velocity: speed [rad/s] at which friction has fallen from ``dead_zone`` to
            ``coulomb_voltage`` (0: classic Coulomb friction).
    """

    gain: float = report.GAIN
    time_constant: float = report.TIME_CONSTANT
    delay: float = report.DELAY
    dead_zone: float = report.DEAD_ZONE_V
    voltage_limit: float = report.VOLTAGE_LIMIT_V
    asymmetry: float = 0.0
    coulomb_voltage: float = report.COULOMB_VOLTAGE_V
    stribeck_velocity: float = report.STRIBECK_VELOCITY

    def __post_init__(self) -> None:
        check_real("gain", self.gain, low=0.0, low_open=True)
        check_real("time_constant", self.time_constant, low=0.0, low_open=True)
        check_real("delay", self.delay, low=0.0, high=10.0)
        check_real("dead_zone", self.dead_zone, low=0.0)
        check_real("voltage_limit", self.voltage_limit, low=0.0, low_open=True)
        check_real("asymmetry", self.asymmetry, low=-1.0, high=1.0, low_open=True, high_open=True)
        check_real("coulomb_voltage", self.coulomb_voltage, low=0.0)
        if self.coulomb_voltage > self.dead_zone:
            raise ValueError(f"coulomb_voltage ({self.coulomb_voltage}) must not exceed dead_zone "
                             f"({self.dead_zone}): kinetic friction <= static friction")
        check_real("stribeck_velocity", self.stribeck_velocity, low=0.0)
        for f in fields(self):  # plain floats (hashable, fast)
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_datasheet(cls, datasheet: report.SRV02Datasheet | None = None,
                       **overrides: Any) -> "JointModel":
        """Nominal model of report 4.1: K = A_m / B_tot, tau = J_eq / B_tot.

        No delay, no friction.
        """
        ds = datasheet if datasheet is not None else report.SRV02Datasheet()
        kw: dict[str, Any] = dict(gain=ds.gain, time_constant=ds.time_constant, delay=0.0,
                                  dead_zone=0.0, coulomb_voltage=0.0)
        kw.update(overrides)
        return cls(**kw)

    def scaled(self, gain: float = 1.0, time_constant: float = 1.0,
               delay: float = 1.0) -> "JointModel":
        """Return a copy with K, tau and d multiplied by factors (report 4.5.4 sweep)."""
        return replace(self, gain=self.gain * gain,
                       time_constant=self.time_constant * time_constant,
                       delay=self.delay * delay)

    def without_delay(self) -> "JointModel":
        """Return the same joint with d = 0."""
        return replace(self, delay=0.0)

    def without_friction(self) -> "JointModel":
        """Return the same joint with dead zone and Coulomb friction switched off."""
        return replace(self, dead_zone=0.0, coulomb_voltage=0.0)

    @property
    def friction_enabled(self) -> bool:
        """True when the dead zone (static friction) is on."""
        return self.dead_zone > 0.0

    # ------------------------------------------------------------------ continuous time
    @property
    def pole(self) -> float:
        """The non-zero open-loop pole -1/tau [rad/s] (report 4.5.2)."""
        return -1.0 / self.time_constant

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (A, B) of x' = A x + B u, x = [theta, omega] (report 6), delay-free."""
        tau = self.time_constant
        return np.array([[0.0, 1.0], [0.0, -1.0 / tau]]), np.array([[0.0], [self.gain / tau]])

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return A (2x2), B (2x1), C (1x2), D (1x1) of report section 6."""
        a, b = self.continuous()
        return a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))

    def augmented_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (A_a, B_a) with x_a = [theta, omega, xi], xi' = r - y.

        Report 6, integral action; r = 0.
        """
        a, b, c, _ = self.matrices()
        aa = np.zeros((3, 3))
        aa[:2, :2] = a
        aa[2, :2] = -c
        return aa, np.vstack([b, [[0.0]]])

    def tf(self) -> ct.TransferFunction:
        """Delay-free position transfer function K / (s (tau s + 1)) [rad/V] (report 4.3)."""
        import control as ct
        return ct.tf([self.gain], [self.time_constant, 1.0, 0.0])

    def velocity_tf(self) -> ct.TransferFunction:
        """Delay-free speed transfer function K / (tau s + 1) [rad/s / V] (report 4.1)."""
        import control as ct
        return ct.tf([self.gain], [self.time_constant, 1.0])

    def pade(self, order: int = 1) -> ct.TransferFunction:
        """Pade approximation of e^{-d s} of the given order (1 when d = 0)."""
        import control as ct
        if not isinstance(order, (int, np.integer)) or isinstance(order, bool) or order < 1:
            raise ValueError(f"pade order must be an integer >= 1, got {order!r}")
        if self.delay == 0.0:
            return ct.tf([1.0], [1.0])
        num, den = ct.pade(self.delay, int(order))
        return ct.tf(num, den)

    def pade_tf(self, order: int = 1) -> ct.TransferFunction:
        """G(s) with the delay replaced by its Pade approximation (report 4.5.2)."""
        return self.tf() * self.pade(order)

    def transfer_function(self, with_delay: bool = False,
                          pade_order: int = 1) -> ct.TransferFunction:
        """G(s), times the Pade approximation of e^{-d s} of ``pade_order`` if ``with_delay``."""
        return self.pade_tf(pade_order) if with_delay and self.delay > 0 else self.tf()

    def state_space(self) -> ct.StateSpace:
        """Return (A, B, C, D) with x = [theta, omega] (report 6), delay-free (python-control)."""
        import control as ct
        return ct.ss(*self.matrices())

    def mimo_tf(self) -> ct.TransferFunction:
        """H(s) = diag(G, G): both joints, decoupled (report 4.3, 4.5.3)."""
        import control as ct
        g = self.tf()
        num = [[g.num[0][0], [0.0]], [[0.0], g.num[0][0]]]
        den = [[g.den[0][0], [1.0]], [[1.0], g.den[0][0]]]
        return ct.tf(num, den)

    # ------------------------------------------------------------------ discrete time
    def delayed(self, ts: float, dead_time: float) -> DelayedDiscreteModel:
        """Return Phi, Gamma0, Gamma1 at period ``ts`` [s].

        For a command that acts ``dead_time`` [s] late.
        """
        a, b = self.continuous()
        return delayed_zoh(a, b, ts, dead_time)

    def discretize(self, ts: float, computation_delay: bool = True,
                   plant_delay: bool = True) -> DelayedDiscreteModel:
        """Return :meth:`delayed` with the dead time of the stack and the plant.

        The dead time is ``ts`` (the stack's one tick of computation: the command computed at tick
        k is applied at k+1) if ``computation_delay``, plus d if ``plant_delay``.
        """
        total = (float(ts) if computation_delay else 0.0) + (self.delay if plant_delay else 0.0)
        return self.delayed(ts, total)

    def discrete_matrices(self, ts: float, computation_delay: bool = True,
                          plant_delay: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                             np.ndarray]:
        """Return (A, B, C, D) of :meth:`discretize` with the delay as delay states (numpy only).

        State [theta, omega, u[k-1], ..., u[k-m]], input u[k], output theta.
        """
        ds = self.discretize(ts, computation_delay, plant_delay).delay_states()
        c = np.zeros((1, ds.nz))
        c[0, 0] = 1.0
        return ds.a, ds.b, c, np.zeros((1, 1))

    def discrete_ss(self, ts: float, computation_delay: bool = True,
                    plant_delay: bool = True) -> ct.StateSpace:
        """:meth:`discrete_matrices` as a python-control discrete state space (period ``ts``)."""
        import control as ct
        return ct.ss(*self.discrete_matrices(ts, computation_delay, plant_delay), float(ts))


@dataclass(frozen=True)
class PlantModel:
    """Both joints of the pantograph (``servo_a``, ``servo_b``) and their encoders (report 4.1)."""

    joints: tuple[JointModel, JointModel] = (JointModel(), JointModel())
    encoder_counts: int = report.ENCODER_COUNTS_PER_REV

    def __post_init__(self) -> None:
        joints = tuple(self.joints)
        if len(joints) != 2 or not all(isinstance(j, JointModel) for j in joints):
            raise ValueError(f"joints must be two JointModel, got {self.joints!r}")
        object.__setattr__(self, "joints", joints)
        if isinstance(self.encoder_counts, bool) or not isinstance(self.encoder_counts,
                                                                   (int, np.integer)) \
                or self.encoder_counts < 1:
            raise ValueError("encoder_counts must be an integer >= 1, got "
                             f"{self.encoder_counts!r}")

    @property
    def encoder_resolution(self) -> float:
        """One encoder count [rad]."""
        return 2.0 * math.pi / self.encoder_counts

    @property
    def quantisation_variance(self) -> float:
        """Variance of the encoder's rounding error, resolution^2 / 12 [rad^2]."""
        return self.encoder_resolution ** 2 / 12.0


#: The identified model of report 4.3 (both joints; bench friction and limit).
IDENTIFIED = JointModel()
#: The nominal model as printed in report 4.1 (no delay, no friction).
NOMINAL = JointModel(*report.NOMINAL_MODEL, dead_zone=0.0)
