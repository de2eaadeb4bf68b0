"""The joint controllers' interface and shared base, for both joints (report 5.1, 5.2, 6.1-6.3).

Common interface :class:`Controller`::

    ctrl.reset(position, velocity, last_command)          # bumpless start / switch
    u = ctrl.compute(ref_position, ref_velocity, ref_acceleration, position, velocity)  # V, (2,)
    u = ctrl.compute(..., velocity, lead_velocity, lead_acceleration)  # the reference at t + lead

``compute`` is called once per tick with the reference (rad, rad/s, rad/s^2) and the state
estimate (rad, rad/s) of both joints; the voltage it returns is applied at the next tick
(DESIGN section 3). All arrays have shape (2,) (joint A, joint B); gains may be scalars or
per-joint (2,). The returned array is owned by the controller and overwritten by the next
call (copy it to keep it).

Shared features (:class:`_Base`):

* saturation awareness: the output is clamped to +/- ``voltage_limit`` (V); ``saturated`` (2,)
  bool tells which joints hit the limit on the last call;
* optional dead-zone compensation: ``dead_zone`` (V) is added as sign(u) * dead_zone on joints
  whose |ref_position - position| exceeds ``dead_zone_threshold`` (rad) (report 4.2.5, 5.1:
  the servos do not move for |V| < 0.25 V at rest);
* optional feed-forward from the reference (``feedforward=True``): u_ff = (tau acc + vel) / K,
  the inverse of K / (s (tau s + 1)), and the velocity error uses the reference velocity. The
  feed-forward is for the time the command acts, ``feedforward_lead`` (s) on: the reference's
  velocity and acceleration then (``lead_velocity``, ``lead_acceleration``: the controller node
  has them from the references either side of that time), or without them the velocity carried
  forward over the lead with the acceleration now;
* bumpless reset: controllers with an integrator initialise it so the first output equals
  ``last_command``; those without one (P, PV) add an offset equal to the first-step jump that
  decays with time constant ``bumpless_time_constant`` (s).

The laws are in :mod:`~pantograph_control.pv_controllers` (P, PV) and
:mod:`~pantograph_control.state_feedback_controller`.
"""
from __future__ import annotations

import math
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

from pantograph_common import report

from . import joint_designs as design
from .controller_defaults import TRACKING_DIRECTION_SMOOTHING
from .joint_designs import DesignError
from .friction import FrictionCompensation
from .law_common import _PLAIN, _ccore, _vec2, _want_compiled, as_joint_models, stored_pair
from .model import ServoModel

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    name: str
    ts: float
    saturated: np.ndarray

    def reset(self, position: Sequence[float], velocity: Sequence[float],
              last_command: Sequence[float]) -> None: ...

    def compute(self, ref_position: Sequence[float], ref_velocity: Sequence[float],
                ref_acceleration: Sequence[float], position: Sequence[float],
                velocity: Sequence[float]) -> np.ndarray: ...


def _gain2(name: str, value: Any) -> np.ndarray:
    try:
        return _vec2(name, value)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise DesignError(msg if msg.startswith(name)
                          else f"{name} must be a number or two numbers "
                          f"(joint A, joint B), got {value!r}") from None


_num = design.design_number


_INPUT_NAMES = ("ref_position", "ref_velocity", "ref_acceleration", "position", "velocity",
                "lead_velocity", "lead_acceleration")

# _PLAIN (law_common): element types whose float() is exactly what storing them in a float64
# array gives: the per-tick fast path of the input check; anything else takes the numpy path.


def _readonly(a: np.ndarray) -> np.ndarray:
    """Return a read-only copy of ``a``.

    The per-tick code works on float copies of the gains made at construction, so an in-place
    change of the array would be silently ignored; refuse it.
    """
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _floats(a: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in a.ravel())


class _Base:
    """Saturation, dead-zone compensation, feed-forward and bumpless offset shared by all.

    The per-tick path (:meth:`compute`) is hand-written in Python floats, joint by joint, instead
    of numpy ufuncs on (2,) arrays: each ufunc call costs about a microsecond of dispatch for two
    multiplies, more than the arithmetic.  The
    arithmetic is the same operations in the same order as the vectorised version
    (test_controllers_floats.py checks it against a numpy reference).  The public arrays
    (``saturated``, ``unsaturated``, ``error``, ``integrator``, the returned command) are still
    updated in place every tick; the gains are read-only arrays (floats are cached from them).
    """

    name = "base"
    _core = None  # the compiled kernel (``_ccore.ControllerCore``) while attached

    def __init__(self, ts: float, model: ServoModel | Sequence[ServoModel] | None = None, *,
                 voltage_limit: float = report.VOLTAGE_LIMIT_V, feedforward: bool = False,
                 dead_zone: float = 0.0, dead_zone_threshold: float = math.radians(0.1),
                 bumpless_time_constant: float = 0.05,
                 feedforward_lead: float | Sequence[float] = 0.0,
                 friction: FrictionCompensation | None = None,
                 compiled: bool | None = None) -> None:
        self._compiled_wanted = compiled  # attached by the subclass once its gains are set
        self.ts = _num("ts", ts, 0.0, lo_open=True)
        ma, mb = as_joint_models(model)
        self.gain_k = _readonly([ma.gain, mb.gain])
        self.tau = _readonly([ma.time_constant, mb.time_constant])
        self._gk = _floats(self.gain_k)
        self._tau = _floats(self.tau)
        self.voltage_limit = _num("voltage_limit", voltage_limit, 0.0, lo_open=True)
        self.feedforward = bool(feedforward)
        lead = _gain2("feedforward_lead", feedforward_lead)
        if np.any(lead < 0.0):
            raise DesignError(f"feedforward_lead must be >= 0 s, got {lead.tolist()}")
        self.feedforward_lead = _readonly(lead)
        self._lead = _floats(self.feedforward_lead)
        if friction is not None and not isinstance(friction, FrictionCompensation):
            raise DesignError(f"friction must be a FrictionCompensation or None, got {friction!r}")
        self.friction = friction if (friction is not None and friction.enabled
                                     and self.feedforward) else None
        self.friction_voltage = np.zeros(2)  # friction feed-forward of the last call (V)
        self.dead_zone = _num("dead_zone", dead_zone, 0.0)
        if self.dead_zone >= self.voltage_limit:
            raise DesignError(f"dead_zone {self.dead_zone} V must be below voltage_limit "
                              f"{self.voltage_limit} V")
        self.dead_zone_threshold = _num("dead_zone_threshold", dead_zone_threshold, 0.0)
        self.bumpless_time_constant = _num("bumpless_time_constant", bumpless_time_constant, 0.0)
        self._decay = (math.exp(-self.ts / self.bumpless_time_constant)
                       if self.bumpless_time_constant > 0 else 0.0)
        self.saturated = np.zeros(2, dtype=bool)
        self.unsaturated = np.zeros(2)  # output before clamping, after compensation (V)
        self.error = np.zeros(2)  # ref_position - position (rad)
        self._u = np.zeros(2)
        self._off0 = self._off1 = 0.0  # bumpless offset (V) per joint
        self._pending: tuple[float, float] | None = None
        self._offset_on = False
        self._row = np.zeros(2)  # scratch of the slow input path
        # per joint: the reference of the last call moves (velocity or acceleration)
        self._moving = (False, False)

    # -- compiled kernel (_ccore.c: the same arithmetic on the gains computed here, bit for bit)
    @property
    def compiled(self) -> bool:
        """Whether ``compute`` runs in the compiled kernel."""
        return self._core is not None

    def _maybe_attach_core(self) -> None:
        if _want_compiled(self._compiled_wanted):
            law, coefficients = self._core_law()
            fr = self.friction
            friction = None if fr is None else (fr.static_v, fr.coulomb_v, fr.stribeck_velocity,
                                                fr.smoothing_velocity)
            base = (self.ts, self._gk, self._tau, self._lead, self.feedforward, friction,
                    self.dead_zone,
                    self.dead_zone_threshold, self._decay, self.voltage_limit,
                    TRACKING_DIRECTION_SMOOTHING)
            integrator = getattr(self, "integrator", None)
            arrays = (self.error, self.unsaturated, self.saturated, self._u, self.friction_voltage,
                      np.zeros(2) if integrator is None else integrator)
            self._core = _ccore.ControllerCore(self, law, base, coefficients, arrays)
            self._core_push()
            # instance attribute: the per-tick call goes straight to C
            self.compute = self._core.compute

    def _core_law(self) -> tuple[str, tuple]:
        raise NotImplementedError

    def use_reference(self) -> None:
        """Detach the compiled kernel (its state carried over): then the Python reference runs."""
        if self._core is not None:
            self._core_pull()
            self._core = None
            del self.compute

    def _core_push(self) -> None:
        if self._core is not None:
            self._core.set_state(self._pending, self._off0, self._off1, self._offset_on,
                                 getattr(self, "_reference_prev", None))

    def _core_pull(self) -> None:
        if self._core is not None:
            self._pending, self._off0, self._off1, self._offset_on, prev = self._core.get_state()
            if hasattr(self, "_reference_prev"):
                self._reference_prev = prev

    def _compute_reference(self, *args: Any) -> np.ndarray:
        """Run the Python reference on the kernel's state: the kernel's slow path.

        For unusual or non-finite inputs; the state is handed back afterwards (also when the
        reference raises).
        """
        self._core_pull()
        try:
            return type(self).compute(self, *args)
        finally:
            self._core_push()

    # -- hooks (Python floats per joint)
    def _law(self, e0: float, e1: float, rv0: float, rv1: float, y0: float, y1: float,
             v0: float, v1: float) -> tuple[float, float]:
        """Return the control law (V) before feed-forward, compensation and clamping."""
        raise NotImplementedError

    def _post(self, e0: float, e1: float, us0: float, us1: float, un0: float, un1: float,
              s0: bool, s1: bool) -> None:
        """Update after clamping (the integrator): us clamped, un unclamped output, s saturated."""

    def _bumpless(self, t0: float, t1: float, u0: float, u1: float) -> tuple[float, float]:
        """Make the first output equal the target t (here: a decaying offset); return the law."""
        if self._decay > 0.0:
            self._off0 = t0 - u0
            self._off1 = t1 - u1
        else:
            self._off0 = self._off1 = 0.0
        return u0, u1

    # -- interface
    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              last_command: Sequence[float] = (0.0, 0.0)) -> None:
        """Bumpless start: the first ``compute`` returns ``last_command`` (V) where possible."""
        _vec2("position", position)
        _vec2("velocity", velocity)
        lc = _vec2("last_command", last_command)
        c = np.clip(lc, -self.voltage_limit, self.voltage_limit)
        self._pending = (float(c[0]), float(c[1]))
        self._off0 = self._off1 = 0.0
        self._offset_on = False
        self.saturated[:] = False
        self._reset_extra()
        self._core_push()

    def _reset_extra(self) -> None:
        pass

    def feedforward_voltage(self, ref_velocity: np.ndarray,
                            ref_acceleration: np.ndarray) -> np.ndarray:
        """u_ff = (tau acc + vel) / K (V), the inverse of K/(s (tau s + 1)) (new array)."""
        return (self.tau * np.asarray(ref_acceleration, float)
                + np.asarray(ref_velocity, float)) / self.gain_k

    def compute(self, ref_position: Sequence[float], ref_velocity: Sequence[float],
                ref_acceleration: Sequence[float], position: Sequence[float],
                velocity: Sequence[float], lead_velocity: Sequence[float] | None = None,
                lead_acceleration: Sequence[float] | None = None) -> np.ndarray:
        if lead_velocity is None and lead_acceleration is None:
            r0, r1, rv0, rv1, ra0, ra1, y0, y1, v0, v1 = self._inputs(
                ref_position, ref_velocity, ref_acceleration, position, velocity)
            lead = self._lead
            # the reference velocity when this command acts on the motor (t + lead), d0, d1 its
            # change over the lead
            d0 = ra0 * lead[0]
            d1 = ra1 * lead[1]
            w0 = rv0 + d0
            w1 = rv1 + d1
            b0, b1 = ra0, ra1
        else:
            r0, r1, rv0, rv1, ra0, ra1, y0, y1, v0, v1, w0, w1, b0, b1 = self._inputs(
                ref_position, ref_velocity, ref_acceleration, position, velocity, lead_velocity,
                lead_acceleration)
            d0 = w0 - rv0
            d1 = w1 - rv1
        e0 = r0 - y0
        e1 = r1 - y1
        self._moving = (rv0 != 0.0 or ra0 != 0.0, rv1 != 0.0 or ra1 != 0.0)
        u0, u1 = self._law(e0, e1, rv0, rv1, y0, y1, v0, v1)
        if self.feedforward:
            tau, gk = self._tau, self._gk
            # the reference when this command acts on the motor (t + lead): w, b its velocity and
            # acceleration
            u0 += (tau[0] * b0 + w0) / gk[0]
            u1 += (tau[1] * b1 + w1) / gk[1]
            fr = self.friction
            if fr is not None:
                # friction where the joint will be then: the estimated velocity carried over the
                # lead by the reference's change of velocity (not the reference velocity: a joint
                # that sticks does not move at it, and the friction's falling branch is negative
                # damping). While the reference moves, in the direction it moves (w0, w1 above: its
                # velocity then), the full static friction when the joint is at rest (break-away at
                # reversals)
                q0 = v0 + d0
                q1 = v1 + d1
                sm = TRACKING_DIRECTION_SMOOTHING
                f0 = fr.voltage_at(q0) if w0 == 0.0 else fr.toward_at(q0, w0, sm)
                f1 = fr.voltage_at(q1) if w1 == 0.0 else fr.toward_at(q1, w1, sm)
                fv = self.friction_voltage
                fv[0] = f0
                fv[1] = f1
                u0 += f0
                u1 += f1
        dz = self.dead_zone
        if self._pending is not None:
            t0, t1 = self._pending
            self._pending = None
            c0 = c1 = 0.0
            if dz > 0.0:
                thr = self.dead_zone_threshold
                if abs(e0) > thr and abs(t0) >= dz:
                    c0 = dz if t0 > 0.0 else -dz
                if abs(e1) > thr and abs(t1) >= dz:
                    c1 = dz if t1 > 0.0 else -dz
            u0, u1 = self._bumpless(t0 - c0, t1 - c1, u0, u1)  # sets the integrator or the offset
            u0 = (u0 + self._off0) + c0
            u1 = (u1 + self._off1) + c1
            self._offset_on = self._off0 != 0.0 or self._off1 != 0.0
        else:
            if self._offset_on:
                u0 += self._off0
                u1 += self._off1
            if dz > 0.0:
                # u += sign(u) dz where |e| > threshold
                thr = self.dead_zone_threshold
                if abs(e0) > thr:
                    if u0 > 0.0:
                        u0 += dz
                    elif u0 < 0.0:
                        u0 -= dz
                if abs(e1) > thr:
                    if u1 > 0.0:
                        u1 += dz
                    elif u1 < 0.0:
                        u1 -= dz
        if self._offset_on:
            decay = self._decay
            self._off0 *= decay
            self._off1 *= decay
            if abs(self._off0) + abs(self._off1) < 1e-12:
                self._off0 = self._off1 = 0.0
                self._offset_on = False
        lim = self.voltage_limit
        s0 = abs(u0) > lim
        s1 = abs(u1) > lim
        us0 = lim if u0 > lim else (-lim if u0 < -lim else u0)
        us1 = lim if u1 > lim else (-lim if u1 < -lim else u1)
        err, uns, sat, out = self.error, self.unsaturated, self.saturated, self._u
        err[0] = e0
        err[1] = e1
        uns[0] = u0
        uns[1] = u1
        sat[0] = s0
        sat[1] = s1
        out[0] = us0
        out[1] = us1
        self._post(e0, e1, us0, us1, u0, u1, s0, s1)
        return out

    def _inputs(self, *values: Any) -> tuple[float, ...]:
        """Return the (2,) inputs (five or seven) as Python floats (A, B of each), checked.

        Raises ValueError naming the bad input (shape, then non-finite, in argument order); no
        state is touched.
        """
        out: list[float] = []
        plain = _PLAIN
        i = 0
        for val in values:
            tv = type(val)
            if tv is np.ndarray:
                pair = val.tolist()  # (iterating an ndarray makes numpy scalars: 10x slower)
            elif tv in plain:  # a scalar: the same value for both joints
                a = float(val)
                out.append(a)
                out.append(a)
                i += 1
                continue
            else:
                pair = val
            try:
                a, b = pair
            except (TypeError, ValueError):
                a = b = None
            if type(a) is not float or type(b) is not float:
                if type(a) in plain and type(b) in plain:
                    a = float(a)
                    b = float(b)
                else:
                    a, b = self._slow_input(i, val)
            out.append(a)
            out.append(b)
            i += 1
        total = sum(out)
        if not math.isfinite(total):  # (a finite sum proves every value finite)
            for i in range(len(values)):
                a, b = out[2 * i], out[2 * i + 1]
                if not (math.isfinite(a) and math.isfinite(b)):
                    raise ValueError(f"{_INPUT_NAMES[i]} must be finite, got {[a, b]}")
        return tuple(out)

    def _slow_input(self, i: int, val: Any) -> tuple[float, float]:
        """Convert anything but plain numbers / pairs of them as numpy does (the array path)."""
        pair = stored_pair(self._row, val)
        if pair is None:
            a = np.asarray(val, dtype=object)
            raise ValueError(f"{_INPUT_NAMES[i]} must have shape (2,) (joint A, joint B), "
                             f"got {val!r} (shape {a.shape})")
        return pair

    @property
    def last_command(self) -> np.ndarray:
        return self._u
