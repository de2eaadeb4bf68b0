"""Discrete-time state observers for both joints at once (report 6.1-6.3).

Every observer estimates x = [theta, omega] (rad, rad/s) of joint A and joint B from the
measured encoder angles and the applied voltages, at a fixed period ``ts`` (s), behind the
common interface :class:`Observer`::

    obs.reset(position, velocity=(0, 0))
    out = obs.update(measured_position, applied_voltage)   # out.position, out.velocity, out.innovation

``update`` is called once per tick k with the angle y[k] read at tick k and the voltage u[k]
applied at tick k (the ``effort`` of ``joint_states``, DESIGN sections 3-4).  u[k] acts on the
plant from tick k on, after the plant's transport delay d, so the model-based observers keep a
short history of applied voltages and propagate x[k] = Phi x[k-1] + Gamma0 u[k-1-n] +
Gamma1 u[k-2-n] (d = n ts + r, see :func:`pantograph_control.model.delayed_zoh`).

The returned :class:`ObserverOutput` and its arrays are owned by the observer and overwritten by
the next ``update``/``reset`` (no allocation per step): copy them to keep them.

Internally the two joints are one 4-state linear system ordered [theta_A, theta_B, omega_A,
omega_B] (block diagonal), so position and velocity are views of one vector.  The per-tick
``update`` is hand-written in Python floats joint by joint (2x2 blocks) rather than numpy
products on that 4-vector: every numpy call on such small arrays costs about a microsecond of
dispatch, more than its arithmetic (test_observers_floats.py checks the float code against the
matrix form).  The filterpy path (``KalmanObserver(steady_state=False)``) keeps
its matrices.

Imports: the designs use ``linear_design`` (numpy + scipy.linalg: python-control's ``acker`` for the
Luenberger gains, the ZOH and bilinear discretisations for the derivative observer, each checked
against python-control / scipy.signal in test_linear_design.py), so no observer loads
python-control (matplotlib, ~30 MB) or ``scipy.signal`` (~50 MB); filterpy is imported only by the
propagated Kalman filter (``steady_state=False``).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
import scipy.linalg

from .design import DesignError, check_poles, design_number
from .friction import FrictionCompensation
from .model import DelayedDiscreteModel, ServoModel

try:  # the compiled per-tick kernels (_ccore.c), built by setup.py; the Python code is the reference
    from . import _ccore
except ImportError:  # a source tree without the build: the reference only
    _ccore = None


def compiled_core_available() -> bool:
    """Whether the compiled observer/controller kernels are built and not switched off by the
    environment (``PANTOGRAPH_PURE_PYTHON_CORE=1`` selects the Python reference everywhere)."""
    return _ccore is not None and os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") in ("", "0")


def _want_compiled(compiled: bool | None) -> bool:
    if compiled is None:
        return compiled_core_available()
    if compiled and _ccore is None:
        raise RuntimeError("the compiled core (pantograph_control._ccore) is not built")
    return bool(compiled)


__all__ = [
    "ObserverOutput",
    "Observer",
    "DerivativeObserver",
    "LuenbergerObserver",
    "KalmanObserver",
    "as_joint_models",
]


@dataclass
class ObserverOutput:
    """Estimate for both joints: position (rad, (2,)), velocity (rad/s, (2,)), innovation (rad, (2,)).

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

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0)) -> ObserverOutput: ...

    def update(self, measured_position: Sequence[float], applied_voltage: Sequence[float]) -> ObserverOutput: ...


# ----------------------------------------------------------------------------- helpers
def as_joint_models(model: ServoModel | Sequence[ServoModel] | None) -> tuple[ServoModel, ServoModel]:
    """One model for both joints, or one per joint (A, B)."""
    if model is None:
        return ServoModel(), ServoModel()
    if isinstance(model, ServoModel):
        return model, model
    try:
        ms = tuple(model)
    except TypeError:
        raise DesignError(f"model must be a ServoModel or two of them, got {type(model).__name__}") from None
    if len(ms) != 2 or not all(isinstance(m, ServoModel) for m in ms):
        raise DesignError("model must be a ServoModel or a pair (joint A, joint B) of ServoModel")
    return ms[0], ms[1]


def _check_ts(ts: float) -> float:
    try:
        v = float(ts)
    except (TypeError, ValueError):
        raise DesignError(f"ts must be a number of seconds, got {ts!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise DesignError(f"ts must be > 0 s, got {ts}")
    return v


def _vec2(name: str, value: Sequence[float]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (2,):
        if a.ndim == 0:
            a = np.full(2, float(a))
        else:
            raise ValueError(f"{name} must have shape (2,) (joint A, joint B), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


#: Element types whose float() is exactly what storing them in a float64 array gives.
_PLAIN = frozenset((float, int, np.float64))


def _pair(buf: np.ndarray, name: str, val) -> tuple[float, float]:
    """One (2,) input of ``update`` as two Python floats (not checked for finiteness).

    Plain numbers take a fast path; anything else is stored into ``buf`` (2,) as numpy does it.
    Raises ValueError naming the input when it is not two numbers.
    """
    tv = type(val)
    if tv in _PLAIN:
        a = float(val)
        return a, a
    try:
        a, b = val.tolist() if tv is np.ndarray else val  # (iterating an ndarray is 10x slower)
    except (TypeError, ValueError):
        a = b = None
    if type(a) is float and type(b) is float:
        return a, b
    if type(a) in _PLAIN and type(b) in _PLAIN:
        return float(a), float(b)
    try:
        n = len(val)
    except TypeError:
        n = 2
    try:
        if n != 2:
            raise ValueError
        buf[:] = val
    except (TypeError, ValueError):
        raise ValueError(f"{name} must have shape (2,) (joint A, joint B), got {val!r}") from None
    return float(buf[0]), float(buf[1])


def _load2(buf: np.ndarray, measured_position: Sequence[float],
           applied_voltage: Sequence[float]) -> tuple[float, float, float, float]:
    """The two (2,) inputs of ``update`` as (y_A, y_B, u_A, u_B) floats, checked.

    Raises ValueError naming the bad input; the observer's state is not touched.
    """
    y0, y1 = _pair(buf, "measured_position", measured_position)
    u0, u1 = _pair(buf, "applied_voltage", applied_voltage)
    if not math.isfinite(y0 + y1 + u0 + u1):  # (a finite sum proves every value finite)
        if not (math.isfinite(y0) and math.isfinite(y1)):
            raise ValueError(f"measured_position must be finite, got {[y0, y1]}")
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise ValueError(f"applied_voltage must be finite, got {[u0, u1]}")
    return y0, y1, u0, u1


def _interleave(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """Assemble per-joint matrices (p x q each) into the joint-interleaved (2p x 2q) one.

    Row i*2 + j / column c*2 + j belong to state/input i/c of joint j.
    """
    p, q = blocks[0].shape
    out = np.zeros((2 * p, 2 * q))
    for j, blk in enumerate(blocks):
        out[j::2, j::2] = blk
    return out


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
        """The compiled kernel's ring -> these lists (while a kernel is attached)."""
        if self.core is not None:
            self._a, self._b, self.ptr = self.core.get_state()

    def sync_to_core(self) -> None:
        """These lists -> the compiled kernel's ring."""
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
    """Attach / detach the compiled kernel of an observer (``_ccore.ObserverCore``): while attached,
    ``update`` is the kernel's (an instance attribute) and it writes the estimate into the same
    arrays; ``_core_kind``/``_core_coefficients``/``_core_arrays`` say what it evaluates."""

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
        """Detach the compiled kernel (its state carried over): from now on the Python reference."""
        if self._core is not None:
            self._core_detach()
            self._core = None
            del self.update

    def _load_inputs(self, measured_position, applied_voltage) -> tuple[float, float, float, float]:
        """The kernel's slow path for unusual inputs (the reference's conversion and errors)."""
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
                             if (self.dead_zone > 0.0 and friction_stribeck_velocity > 0.0) else None)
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
        # per joint as floats for the update: (phi00, phi01, phi10, phi11), (g0_0, g0_1), (g1_0, g1_1)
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
        """Start from x = [position, velocity]; the voltage history is filled with ``voltage`` (V)."""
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
        """What the fixed-gain kernel evaluates (gains and matrices computed by the design here)."""
        fr = self.friction
        friction = None if fr is None else (fr.static_v, fr.coulomb_v, fr.stribeck_velocity, fr.smoothing_velocity)
        band = self._m_f if self._mb_f is None else self._mb_f
        return (self._phi_f[0], self._phi_f[1], self._g0_f[0], self._g0_f[1], self._g1_f[0], self._g1_f[1],
                self.fractional, self._m_f[0], self._m_f[1], self.dead_zone, self.stiction_velocity, friction,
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
        if fr is not None:
            # moving: the drive less the friction at the estimated velocity; at rest: stuck inside the dead zone
            if abs(om0) <= vs and abs(a0) <= dz:
                a0 = a1 = 0.0
            else:
                f = fr.voltage_at(om0)
                a0 -= f
                a1 -= f
            if abs(om1) <= vs and abs(b0) <= dz:
                b0 = b1 = 0.0
            else:
                f = fr.voltage_at(om1)
                b0 -= f
                b1 -= f
            return a0, b0, a1, b1
        if abs(om0) <= vs:
            if abs(a0) <= dz:
                a0 = 0.0
            if abs(a1) <= dz:
                a1 = 0.0
        if abs(om1) <= vs:
            if abs(b0) <= dz:
                b0 = 0.0
            if abs(b1) <= dz:
                b1 = 0.0
        return a0, b0, a1, b1

    def _fixed_gain_update(self, y0: float, y1: float, ua: float, ub: float,
                           m_f: tuple[tuple[float, float], tuple[float, float]]) -> ObserverOutput:
        """predict x- = Phi x + Gamma0 u[k-1-n] + Gamma1 u[k-2-n]; correct x = x- + M (y - C x-).

        Per joint j in floats: the 2x2 block of Phi, the 2-vectors Gamma0, Gamma1 and M = m_f[j], or
        the band gain of joint j where its last estimated speed is below ``band_velocity`` (> 0).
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


# ----------------------------------------------------------------------------- derivative
class DerivativeObserver(_Compiled):
    """Velocity from a filtered derivative of the measured angle (report 6.1, 5.2 appendix).

    omega_hat = H(s) y with H(s) = wc^2 s / (s^2 + 2 zeta wc s + wc^2): cutoff ``cutoff`` wc
    (rad/s, report 50 rad/s) and damping ``damping`` (0.9), discretised at ``ts`` by Tustin
    (default; ``method='tustin'``) or exactly for a ZOH-held input (``method='zoh'``).  The
    position estimate is the measured angle.  The applied voltage is not used.
    """

    name = "derivative"
    _core_kind = "derivative"

    def __init__(self, ts: float, cutoff: float = 50.0, damping: float = 0.9,
                 method: str = "tustin", compiled: bool | None = None) -> None:
        self.ts = _check_ts(ts)
        try:
            cutoff = float(cutoff)
            damping = float(damping)
        except (TypeError, ValueError):
            raise DesignError("derivative observer cutoff and damping must be numbers") from None
        if not (math.isfinite(cutoff) and cutoff > 0):
            raise DesignError(f"derivative observer cutoff must be > 0 rad/s, got {cutoff}")
        if not (math.isfinite(damping) and damping > 0):
            raise DesignError(f"derivative observer damping must be > 0, got {damping}")
        if method not in ("tustin", "zoh"):
            raise DesignError(f"derivative observer method must be 'tustin' or 'zoh', got {method!r}")
        if method == "tustin" and cutoff * self.ts >= 2.0:
            raise DesignError(f"derivative cutoff {cutoff} rad/s is beyond the Nyquist range at ts = {self.ts} s")
        from pantograph_common.model import zoh

        from .linear_design import c2d_bilinear  # numpy + scipy.linalg (not scipy.signal, ~50 MB)

        self.cutoff, self.damping, self.method = cutoff, damping, method
        wc = cutoff
        a = np.array([[0.0, 1.0], [-wc * wc, -2.0 * damping * wc]])
        b = np.array([[0.0], [wc * wc]])
        c = np.array([[0.0, 1.0]])  # H(s) = wc^2 s / (...): output = z2 with z = [filtered y, its derivative]
        d = np.zeros((1, 1))
        if method == "tustin":
            ad, bd, cd, dd = c2d_bilinear(a, b, c, d, self.ts)
        else:
            (ad, bd), cd, dd = zoh(a, b, self.ts), c, d
        self._ad1, self._bd1, self._cd1, self._dd1 = ad, bd, cd, dd
        self.a4 = _interleave([ad, ad])
        self.b4 = _interleave([bd, bd])
        self.c4 = _interleave([cd, cd])  # (2, 4)
        self.d4 = _interleave([dd, dd])  # (2, 2)
        # the same as floats for the update (both joints share the filter)
        self._a_f = tuple(float(v) for v in ad.ravel())
        self._b_f = tuple(float(v) for v in bd.ravel())
        self._c_f = tuple(float(v) for v in cd.ravel())
        self._d_f = float(dd[0, 0])
        self._z = [0.0, 0.0, 0.0, 0.0]  # filter state [z1_A, z1_B, z2_A, z2_B]
        self._in = np.zeros(2)
        self._pos = np.zeros(2)
        self._vel = np.zeros(2)
        self.output = ObserverOutput(self._pos, self._vel, np.zeros(2))
        # steady state for a constant input y0: z = (I - Ad)^-1 Bd y0  (output 0: H(0) = 0)
        self._zss = np.linalg.solve(np.eye(2) - ad, bd).ravel()
        # direction to add an initial velocity v0: least-norm dz with Cd dz = v0
        self._zv = np.linalg.pinv(cd).ravel()
        if _want_compiled(compiled):
            self._attach_core()

    def _core_coefficients(self) -> tuple:
        return (self.ts, self._a_f, self._b_f, self._c_f, self._d_f)

    def _core_arrays(self) -> tuple:
        return (self._pos, self._vel, self.output.innovation)

    def _core_attached(self, core) -> None:
        core.set_state(self._z)

    def _core_detach(self) -> None:
        self._z = self._core.get_state()

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              voltage: Sequence[float] = (0.0, 0.0)) -> ObserverOutput:
        p = _vec2("position", position)
        v = _vec2("velocity", velocity)
        _vec2("voltage", voltage)
        # the filter state continues the last sample: the first update then differentiates from p
        z = np.zeros(4)
        for j in range(2):
            z[j::2] = self._zss * p[j] + self._zv * v[j]
        self._z = z.tolist()
        if self._core is not None:
            self._core.set_state(self._z)
        self._pos[:] = p
        self._vel[:] = v
        self.output.innovation[:] = 0.0
        return self.output

    def update(self, measured_position: Sequence[float], applied_voltage: Sequence[float]) -> ObserverOutput:
        y0, y1, _u0, _u1 = _load2(self._in, measured_position, applied_voltage)
        pos, vel = self._pos, self._vel
        p0, p1 = pos.tolist()
        w0, w1 = vel.tolist()
        ts = self.ts
        inn = self.output.innovation
        # innovation: measured minus the constant-velocity prediction from the last estimate
        inn[0] = y0 - (w0 * ts + p0)
        inn[1] = y1 - (w1 * ts + p1)
        # output v = Cd z + Dd y ; state z <- Ad z + Bd y  (per joint, 2x2 filter)
        za0, zb0, za1, zb1 = self._z  # z1_A, z1_B, z2_A, z2_B
        a00, a01, a10, a11 = self._a_f
        b0, b1 = self._b_f
        c0, c1 = self._c_f
        d = self._d_f
        vel[0] = (c0 * za0 + c1 * za1) + d * y0
        vel[1] = (c0 * zb0 + c1 * zb1) + d * y1
        self._z = [b0 * y0 + (a00 * za0 + a01 * za1), b0 * y1 + (a00 * zb0 + a01 * zb1),
                   b1 * y0 + (a10 * za0 + a11 * za1), b1 * y1 + (a10 * zb0 + a11 * zb1)]
        pos[0] = y0
        pos[1] = y1
        return self.output


# ----------------------------------------------------------------------------- Luenberger
class LuenbergerObserver(_ModelBased):
    """Luenberger observer in discrete time, current-estimator form (report 6.2).

    predict  x- = Phi x + Gamma0 u[k-1-n] + Gamma1 u[k-2-n]   (applied voltages, plant delay)
    correct  x  = x- + M (y - C x-)

    Designed in discrete time from the continuous poles (default (-400, -100) rad/s, report
    6.2.1) mapped by z = exp(p ts): M = acker(Phi', (C Phi)')' so eig(Phi - M C Phi) = z.  A
    continuous gain ``gain`` (L, e.g. from the LQ-duality design) can be given instead: its
    observer poles eig(A - L C) are mapped the same way.
    ``dead_zone`` (V, 0 = off) / ``stiction_velocity`` (rad/s): model the static friction in the
    prediction (see :meth:`_ModelBased._inputs`).
    """

    name = "luenberger"

    def __init__(self, ts: float, model: ServoModel | Sequence[ServoModel] | None = None,
                 poles: Sequence[complex] | None = (-400.0, -100.0), gain: Sequence[float] | None = None,
                 delay_compensation: bool = True, dead_zone: float = 0.0,
                 stiction_velocity: float = 0.2, friction_stribeck_velocity: float = 0.0,
                 compiled: bool | None = None) -> None:
        from .linear_design import acker  # python-control's acker, without its import (matplotlib, ~30 MB)

        super().__init__(model, ts, delay_compensation, dead_zone, stiction_velocity, friction_stribeck_velocity)
        if gain is not None:
            lg = np.asarray(gain, dtype=float).ravel()
            if lg.shape != (2,) or not np.isfinite(lg).all():
                raise DesignError(f"Luenberger gain must be 2 finite numbers, got {gain!r}")
            a, _b, c, _d = self.models[0].matrices()
            cont = np.linalg.eigvals(a - lg.reshape(2, 1) @ c)
            if np.any(cont.real >= 0):
                raise DesignError(f"Luenberger gain {lg.tolist()} gives unstable observer poles {cont.tolist()}")
            poles = cont
        cont_poles = check_poles(poles, 2, "Luenberger observer poles")
        self.continuous_poles = cont_poles
        z = np.exp(cont_poles * self.ts)
        ms = []
        for dm in self.discrete:
            c = np.array([[1.0, 0.0]])
            m = np.asarray(acker(dm.phi.T, (c @ dm.phi).T, z), dtype=float).reshape(2)
            ms.append(m.reshape(2, 1))
            eig = np.linalg.eigvals(dm.phi - m.reshape(2, 1) @ c @ dm.phi)
            if not np.all(np.abs(eig) < 1.0) or not np.all(np.isfinite(m)):
                raise DesignError(f"Luenberger observer unstable in discrete time (|z| = {np.abs(eig).tolist()})")
        self.gain_discrete = np.hstack([m.ravel()[:, None] for m in ms])  # (2 states, 2 joints)
        self.m4 = _interleave(ms)  # (4, 2)
        self._m_f = tuple((float(m[0, 0]), float(m[1, 0])) for m in ms)
        if _want_compiled(compiled):
            self._attach_core()

    def update(self, measured_position: Sequence[float], applied_voltage: Sequence[float]) -> ObserverOutput:
        y0, y1, u0, u1 = _load2(self._in, measured_position, applied_voltage)
        return self._fixed_gain_update(y0, y1, u0, u1, self._m_f)


# ----------------------------------------------------------------------------- Kalman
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
        super().__init__(model, ts, delay_compensation, dead_zone, stiction_velocity, friction_stribeck_velocity)
        if not isinstance(band_gain, (bool, np.bool_)):
            raise DesignError(f"Kalman band_gain must be true or false, got {band_gain!r}")
        if noise not in ("continuous", "discrete"):
            raise DesignError(f"Kalman noise mapping must be 'continuous' or 'discrete', got {noise!r}")
        qc = _weight2(q, "Kalman Q")
        try:
            r = float(r)
        except (TypeError, ValueError):
            raise DesignError(f"Kalman R must be a number, got {r!r}") from None
        if not (math.isfinite(r) and r > 0):
            raise DesignError(f"Kalman R must be > 0, got {r}")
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
        # the compiled kernel runs the fixed-gain update (steady_state); filterpy's propagation stays Python
        if self.steady_state and _want_compiled(compiled):
            self._attach_core()

    def _design_band_gain(self, qc: np.ndarray, rd: float, band_velocity: float | None) -> None:
        """The steady-state gain of the model linearised on the Stribeck branch (class docstring)."""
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
        """filterpy's KalmanFilter on the interleaved 4-state model, at the steady-state P."""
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
        """The filterpy ``KalmanFilter`` (built on first use when ``steady_state``; it is not
        stepped then)."""
        if self._kf is None:
            self._kf = self._make_filter()
        return self._kf

    def _reset_extra(self) -> None:
        if self._kf is not None:
            self._kf.x = self._x.reshape(4, 1).copy()
            self._kf.P = self.p_post.copy()

    def update(self, measured_position: Sequence[float], applied_voltage: Sequence[float]) -> ObserverOutput:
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
