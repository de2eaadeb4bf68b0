"""The observers' shared parts (report 6.1-6.3).

The estimate and the interface, the ring of applied voltages, the compiled kernel's attachment
and the model-based observers' base.

Every observer estimates x = [theta, omega] (rad, rad/s) of joint A and joint B from the
measured encoder angles and the applied voltages (V), at a fixed period ``ts`` (s), behind the
common interface :class:`Observer`::

    obs.reset(position, velocity=(0, 0))
    out = obs.update(measured_position, applied_voltage)   # out.position, .velocity, .innovation

``update`` is called once per tick k with the angle y[k] read at tick k and the voltage u[k]
applied at tick k (the ``effort`` of ``joint_states``, DESIGN sections 3-4). u[k] acts on the
plant from tick k on, after the plant's transport delay d, so the model-based observers keep a
short history of applied voltages and propagate x[k] = Phi x[k-1] + Gamma0 u[k-1-n] +
Gamma1 u[k-2-n] (d = n ts + r, see :func:`pantograph_control.model.delayed_zoh`).

The returned :class:`ObserverOutput` and its arrays are owned by the observer and overwritten by
the next ``update``/``reset`` (no allocation per step): copy them to keep them.

Internally the two joints are one 4-state linear system ordered [theta_A, theta_B, omega_A,
omega_B] (block diagonal), so position and velocity are views of one vector. The per-tick
``update`` is written in Python floats joint by joint (2x2 blocks) rather than numpy products on
that 4-vector, because numpy's dispatch on such small arrays costs more than the arithmetic
(test_observers_floats.py checks the float code against the matrix form).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from .joint_designs import DesignError
from .friction import FrictionCompensation
from .law_common import _ccore, _check_ts, _load2, _vec2, as_joint_models
from .model import DelayedDiscreteModel

__all__ = ["ObserverOutput", "Observer"]


@dataclass
class ObserverOutput:
    """Estimate for both joints: position (rad), velocity (rad/s), innovation (rad), each (2,).

    innovation = measured position - predicted position (before the correction).
    """

    position: np.ndarray
    velocity: np.ndarray
    innovation: np.ndarray

    def copy(self) -> "ObserverOutput":
        return ObserverOutput(self.position.copy(), self.velocity.copy(), self.innovation.copy())


@runtime_checkable
class Observer(Protocol):
    name: str
    ts: float

    def reset(self, position: Sequence[float],
              velocity: Sequence[float] = (0.0, 0.0)) -> ObserverOutput: ...

    def update(self, measured_position: Sequence[float],
               applied_voltage: Sequence[float]) -> ObserverOutput: ...


def _interleave(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """Assemble per-joint matrices (p x q each) into the joint-interleaved (2p x 2q) one.

    Row i*2 + j / column c*2 + j belong to state/input i/c of joint j.
    """
    p, q = blocks[0].shape
    out = np.zeros((2 * p, 2 * q))
    for j, blk in enumerate(blocks):
        out[j::2, j::2] = blk
    return out


def _model_input(fr: FrictionCompensation | None, om: float, u0: float, u1: float, vs: float,
                 dz: float) -> tuple[float, float]:
    """One joint's (u[k-1-n], u[k-2-n]) as the model sees them (:meth:`_ModelBased._inputs`).

    om: the estimated velocity (rad/s), vs: the stiction velocity (rad/s), dz: the dead zone (V).
    With the friction model, a moving joint sees the drive less the friction at ``om`` and a
    joint at rest is stuck inside the dead zone; without it, a joint at rest ignores each drive
    inside the dead zone.
    """
    if fr is not None:
        if abs(om) <= vs and abs(u0) <= dz:
            return 0.0, 0.0
        f = fr.voltage_at(om)
        return u0 - f, u1 - f
    if abs(om) <= vs:
        if abs(u0) <= dz:
            u0 = 0.0
        if abs(u1) <= dz:
            u1 = 0.0
    return u0, u1


class _DelayLine:
    """Ring buffer of applied voltages (joint A, joint B) giving u[k-1-n] and u[k-2-n].

    Python floats in two lists (read every tick by the float update); ``buf`` gives them as a
    (n + 2, 2) array for inspection.
    """

    def __init__(self, n_delay: int) -> None:
        self.n = int(n_delay)
        self.size = self.n + 2
        self._a = [0.0] * self.size
        self._b = [0.0] * self.size
        self.ptr = 0  # slot of the newest entry u[k-1]
        self.core = None  # the compiled kernel holding the ring while attached

    def sync_from_core(self) -> None:
        """Copy the compiled kernel's ring into these lists (while a kernel is attached)."""
        if self.core is not None:
            self._a, self._b, self.ptr = self.core.get_state()

    def sync_to_core(self) -> None:
        """Copy these lists into the compiled kernel's ring."""
        if self.core is not None:
            self.core.set_state(self._a, self._b, self.ptr)

    @property
    def buf(self) -> np.ndarray:
        """The ring as a (size, 2) array (a copy; slot ``ptr`` is the newest entry)."""
        self.sync_from_core()
        return np.column_stack([self._a, self._b])

    def fill(self, u: Sequence[float]) -> None:
        self._a = [float(u[0])] * self.size
        self._b = [float(u[1])] * self.size

    def older(self) -> tuple[float, float, float, float]:
        """(u[k-1-n] of A, of B, u[k-2-n] of A, of B)."""
        i0 = (self.ptr - self.n) % self.size
        i1 = (i0 - 1) % self.size
        return self._a[i0], self._b[i0], self._a[i1], self._b[i1]

    def push(self, ua: float, ub: float) -> None:
        ptr = self.ptr = (self.ptr + 1) % self.size
        self._a[ptr] = ua
        self._b[ptr] = ub


class _Compiled:
    """Attach / detach the compiled kernel of an observer (``_ccore.ObserverCore``).

    While attached, ``update`` is the kernel's (an instance attribute) and it writes the estimate
    into the same arrays; ``_core_kind``/``_core_coefficients``/``_core_arrays`` say what it
    evaluates.
    """

    _core = None

    @property
    def compiled(self) -> bool:
        """Whether ``update`` runs in the compiled kernel."""
        return self._core is not None

    def _attach_core(self) -> None:
        core = _ccore.ObserverCore(self, self.output, self._core_kind, self._core_coefficients(),
                                   self._core_arrays())
        self._core = core
        self._core_attached(core)
        self.update = core.update

    def _core_attached(self, core) -> None:
        pass

    def use_reference(self) -> None:
        """Detach the compiled kernel (its state carried over): then the Python reference runs."""
        if self._core is not None:
            self._core_detach()
            self._core = None
            del self.update

    def _load_inputs(self, measured_position,
                     applied_voltage) -> tuple[float, float, float, float]:
        """Load unusual inputs for the kernel: the reference's conversion and errors."""
        return _load2(self._in, measured_position, applied_voltage)


class _ModelBased(_Compiled):
    """Shared plumbing of the model-based observers: discrete model, delay line, output buffers."""

    name = "model"
    _core_kind = "fixed_gain"

    def __init__(self, model, ts: float, delay_compensation: bool, dead_zone: float = 0.0,
                 stiction_velocity: float = 0.2, friction_stribeck_velocity: float = 0.0) -> None:
        self.models = as_joint_models(model)
        try:
            self.dead_zone = float(dead_zone)
            self.stiction_velocity = float(stiction_velocity)
        except (TypeError, ValueError):
            raise DesignError("dead_zone and stiction_velocity must be numbers") from None
        if not (math.isfinite(self.dead_zone) and self.dead_zone >= 0):
            raise DesignError(f"dead_zone must be >= 0 V, got {dead_zone}")
        if not (math.isfinite(self.stiction_velocity) and self.stiction_velocity >= 0):
            raise DesignError(f"stiction_velocity must be >= 0 rad/s, got {stiction_velocity}")
        self.ts = _check_ts(ts)
        try:
            self.friction = (FrictionCompensation(self.dead_zone, 0.0, friction_stribeck_velocity)
                             if (self.dead_zone > 0.0
                                 and friction_stribeck_velocity > 0.0) else None)
        except (TypeError, ValueError) as exc:
            raise DesignError(f"observer friction: {exc}") from None
        self.delay_compensation = bool(delay_compensation)
        dms: list[DelayedDiscreteModel] = []
        for m in self.models:
            dms.append(m.delayed(self.ts, m.delay if self.delay_compensation else 0.0))
        if dms[0].n_delay != dms[1].n_delay:
            raise DesignError("both joints' delays must span the same number of samples "
                              f"({dms[0].n_delay} vs {dms[1].n_delay} at ts = {self.ts} s)")
        self.discrete = tuple(dms)
        self.phi = _interleave([d.phi for d in dms])  # (4, 4)
        self.gamma0 = _interleave([d.gamma0 for d in dms])  # (4, 2)
        self.gamma1 = _interleave([d.gamma1 for d in dms])  # (4, 2)
        self.fractional = bool(np.any(self.gamma1 != 0.0))
        # per joint as floats for the update: (phi00, phi01, phi10, phi11), (g0_0, g0_1), (g1_0,
        # g1_1)
        self._phi_f = tuple(tuple(float(v) for v in d.phi.ravel()) for d in dms)
        self._g0_f = tuple(tuple(float(v) for v in d.gamma0.ravel()) for d in dms)
        self._g1_f = tuple(tuple(float(v) for v in d.gamma1.ravel()) for d in dms)
        self.delay_line = _DelayLine(dms[0].n_delay)
        # the gain of the friction model's Stribeck band (KalmanObserver band_gain): off unless set
        self.band_velocity = 0.0
        self._mb_f: tuple[tuple[float, float], tuple[float, float]] | None = None
        self._x = np.zeros(4)
        self._in = np.zeros(2)
        self.output = ObserverOutput(self._x[:2], self._x[2:], np.zeros(2))

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              voltage: Sequence[float] = (0.0, 0.0)) -> ObserverOutput:
        """Start from x = [position, velocity]; fill the voltage history with ``voltage`` (V)."""
        p = _vec2("position", position)
        v = _vec2("velocity", velocity)
        u = _vec2("voltage", voltage)
        self._x[:2] = p
        self._x[2:] = v
        self.delay_line.sync_from_core()  # (the ring's slot pointer moved on in the kernel)
        self.delay_line.fill(u)
        self.delay_line.sync_to_core()
        self.output.innovation[:] = 0.0
        self._reset_extra()
        return self.output

    def _reset_extra(self) -> None:
        pass

    def _core_coefficients(self) -> tuple:
        """Return what the fixed-gain kernel evaluates (the gains and matrices designed here)."""
        fr = self.friction
        friction = None if fr is None else (fr.static_v, fr.coulomb_v, fr.stribeck_velocity,
                                            fr.smoothing_velocity)
        band = self._m_f if self._mb_f is None else self._mb_f
        return (self._phi_f[0], self._phi_f[1], self._g0_f[0], self._g0_f[1], self._g1_f[0],
                self._g1_f[1],
                self.fractional, self._m_f[0], self._m_f[1], self.dead_zone,
                self.stiction_velocity, friction,
                self.delay_line.n, band[0], band[1], self.band_velocity)

    def _core_arrays(self) -> tuple:
        return (self._x, self.output.innovation)

    def _core_attached(self, core) -> None:
        self.delay_line.core = core
        self.delay_line.sync_to_core()

    def _core_detach(self) -> None:
        self.delay_line.sync_from_core()
        self.delay_line.core = None

    def _inputs(self, om0: float, om1: float) -> tuple[float, float, float, float]:
        """(u[k-1-n] A, B, u[k-2-n] A, B) as the model should see them (omega_hat = om0, om1).

        Static friction (report 4.2.5): a joint that is (nearly) at rest does not respond to a
        drive inside the dead zone.  Where |omega_hat| <= stiction_velocity and |u| <= dead_zone
        the model input is taken as 0; the linear model would otherwise predict a creeping
        motion K u and bias the estimate (by up to K/(tau (l1/tau + l2)) rad and K rad/s per
        volt of residual drive), which would stop an integrating controller short of the target.
        With ``friction`` (a :class:`~pantograph_control.friction.FrictionCompensation`, from
        ``friction_stribeck_velocity`` > 0) a moving joint's input is the drive less the friction
        at the estimated velocity (the plant's Stribeck branch: 0.25 V at rest falling to 0 at
        0.1 rad/s): without it a joint tracking slowly (the 2 cm circle's joints stay below
        0.17 rad/s) on less than the dead zone is modelled as stuck, or as moving on the whole
        drive, and the Kalman filter (velocity gain 0.24 s^-2) never corrects its velocity.
        """
        a0, b0, a1, b1 = self.delay_line.older()
        dz = self.dead_zone
        if dz <= 0.0:
            return a0, b0, a1, b1
        vs = self.stiction_velocity
        fr = self.friction
        a0, a1 = _model_input(fr, om0, a0, a1, vs, dz)
        b0, b1 = _model_input(fr, om1, b0, b1, vs, dz)
        return a0, b0, a1, b1

    def _fixed_gain_update(self, y0: float, y1: float, ua: float, ub: float,
                           m_f: tuple[tuple[float, float], tuple[float, float]]) -> ObserverOutput:
        """Predict x- = Phi x + Gamma0 u[k-1-n] + Gamma1 u[k-2-n]; correct x = x- + M (y - C x-).

        Per joint j in floats: the 2x2 block of Phi, the 2-vectors Gamma0, Gamma1 and M = m_f[j],
        or the band gain of joint j where its last estimated speed is below ``band_velocity`` (>
        0).
        """
        x = self._x
        th0, th1, om0, om1 = x.tolist()
        a0, b0, a1, b1 = self._inputs(om0, om1)
        (p00, p01, p10, p11), (q00, q01, q10, q11) = self._phi_f
        (g00, g01), (h00, h01) = self._g0_f
        pth0 = p00 * th0 + p01 * om0 + g00 * a0
        pom0 = p10 * th0 + p11 * om0 + g01 * a0
        pth1 = q00 * th1 + q01 * om1 + h00 * b0
        pom1 = q10 * th1 + q11 * om1 + h01 * b0
        if self.fractional:
            (g10, g11), (h10, h11) = self._g1_f
            pth0 += g10 * a1
            pom0 += g11 * a1
            pth1 += h10 * b1
            pom1 += h11 * b1
        i0 = y0 - pth0
        i1 = y1 - pth1
        (m00, m01), (m10, m11) = m_f
        bv = self.band_velocity
        if bv > 0.0:
            (b00, b01), (b10, b11) = self._mb_f
            if abs(om0) < bv:
                m00, m01 = b00, b01
            if abs(om1) < bv:
                m10, m11 = b10, b11
        x[0] = pth0 + m00 * i0
        x[1] = pth1 + m10 * i1
        x[2] = pom0 + m01 * i0
        x[3] = pom1 + m11 * i1
        inn = self.output.innovation
        inn[0] = i0
        inn[1] = i1
        self.delay_line.push(ua, ub)
        return self.output

