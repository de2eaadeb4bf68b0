"""Discrete-time joint controllers for both joints at once (report 5.1, 5.2, 6.1-6.3).

Common interface :class:`Controller`::

    ctrl.reset(position, velocity, last_command)          # bumpless start / switch
    u = ctrl.compute(ref_position, ref_velocity, ref_acceleration, position, velocity)  # V, (2,)

``compute`` is called once per tick with the reference (rad, rad/s, rad/s^2) and the state
estimate (rad, rad/s) of both joints; the voltage it returns is applied at the next tick
(DESIGN section 3).  All arrays have shape (2,) (joint A, joint B); gains may be scalars or
per-joint (2,).  The returned array is owned by the controller and overwritten by the next
call (copy it to keep it).

Shared features (:class:`_Base`):

* saturation awareness: the output is clamped to +/- ``voltage_limit`` (V); ``saturated`` (2,)
  bool tells which joints hit the limit on the last call;
* optional dead-zone compensation: ``dead_zone`` (V) is added as sign(u) * dead_zone on joints
  whose |ref_position - position| exceeds ``dead_zone_threshold`` (rad) (report 4.2.5, 5.1:
  the servos do not move for |V| < 0.25 V at rest);
* optional feed-forward from the reference (``feedforward=True``): u_ff = (tau acc + vel) / K,
  the inverse of K / (s (tau s + 1)), and the velocity error uses the reference velocity;
* bumpless reset: controllers with an integrator initialise it so the first output equals
  ``last_command``; those without one (P, PV) add an offset equal to the first-step jump that
  decays with time constant ``bumpless_time_constant`` (s).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from pantograph_common import report

from . import analysis, design
from .design import DesignError
from .friction import FrictionCompensation
from .model import ServoModel
from .observers import (DerivativeObserver, KalmanObserver, LuenbergerObserver, Observer,
                        as_joint_models, _PLAIN, _ccore, _vec2, _want_compiled)

__all__ = [
    "Controller",
    "PController",
    "PVController",
    "StateFeedbackController",
    "CONTROLLER_NAMES",
    "OBSERVER_NAMES",
    "DEFAULT_STATE_FEEDBACK_POLES",
    "DEFAULT_LQ_R",
    "DEFAULT_LQ_BANDWIDTH",
    "make_controller",
    "make_observer",
    "STICTION_DEFAULTS",
    "OBSERVER_DEAD_ZONE",
]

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
#: Report 6.1.2, 6.2.2, 6.3.2 "cutoff frequency" (rad/s), read as the closed-loop bandwidth r -> y
#: the LQ design is tuned to (see :func:`pantograph_control.design.design_state_feedback_lq`).
#: Derivative: 6 rather than the report's 10 rad/s, because with the 50 rad/s derivative filter
#: and the 11 ms loop delay (10 ms plant + one sample) the 10 rad/s design is unstable
#: (gain margin 0.89); 6 rad/s keeps GM 1.8, PM 30 deg, like the pole-placement design.
#: Stiction handling that :func:`make_controller` applies unless told otherwise (set to 0 to get
#: the report's plain laws): partial dead-zone compensation 0.15 V beyond 0.3 deg of error, and
#: (state feedback) an integrator that holds within 0.3 deg.  Tuned on the simulator's friction
#: (0.25 V static, Stribeck): without them the integrating loops with the derivative observer
#: hunt +/-0.5 deg (stick-slip) and the others stop 0.1-0.35 deg short; with them all seven
#: combinations of report 6 stop within 0.35 deg of a 25 deg step in < 0.75 s.
STICTION_DEFAULTS: dict[str, float] = {
    "dead_zone": 0.15,
    "dead_zone_threshold": math.radians(0.3),
    "integrator_deadband": math.radians(0.3),
}
#: Integrator deadband while the reference moves (``integrator_deadband_tracking``), per observer
#: [rad]; the deadband (STICTION_DEFAULTS) is for holding a set point, where a stuck joint would
#: otherwise hunt. While a path runs a deadband freezes the integrator at whatever it held when the
#: error last fell below it, a stale offset the position error then balances (1-2 mrad on the 2 cm
#: circle). Luenberger: integrated in full. Kalman: the deadband kept (with the report's single gain
#: its estimate runs ahead of a joint stuck in the friction, and integrating that error made the
#: circle worse); derivative: kept (no friction compensation there, not measured).
TRACKING_INTEGRATOR_DEADBAND: dict[str, float | None] = {"derivative": None, "luenberger": 0.0, "kalman": None}
#: Velocity [rad/s] over which the friction compensation of a moving reference turns with the
#: reference's direction (:meth:`FrictionCompensation.toward_at`): at the 2 cm circle's reversals
#: (0.2 rad/s^2) 25 ms.
TRACKING_DIRECTION_SMOOTHING = 0.005
#: Static-friction voltage the model-based observers assume by default (report 4.3: 0.25 V).
OBSERVER_DEAD_ZONE = report.DEAD_ZONE_V
#: Friction the model-based observers' prediction takes off the applied voltage by default: the
#: simulator's curve (report 4.2.5: 0.25 V at rest, falling to 0 at 0.1 rad/s), and a joint below
#: ``stiction_velocity`` with a drive inside the dead zone is held (see observers._ModelBased._inputs).
OBSERVER_FRICTION: dict[str, float] = {"dead_zone": OBSERVER_DEAD_ZONE, "friction_stribeck_velocity": report.STRIBECK_VELOCITY,
                                       "stiction_velocity": 0.02}
#: The Kalman observer's second gain on the friction's Stribeck branch (observers.KalmanObserver
#: ``band_gain``) by default: with the report's single gain (poles near -22.6 rad/s) the friction-aware
#: prediction's error grows on that branch (+64 rad/s) and the estimate ran up to 8 mrad and 0.3 rad/s
#: ahead of a joint stuck at the 2 cm circle's velocity reversals (Kalman + LQ 1.34 mm RMS, the
#: friction feed-forward, which reads the estimated speed, then too small to break the joint away).
KALMAN_BAND_GAIN = True
#: The state-feedback law + observer pairs that act on the state predicted over the loop's dead time
#: (the controller node's model.DeadTimePredictor, ``delay_compensation``; configuration.uses_prediction).
#: Not LQ + Luenberger: its design keeps PM 38 deg and 18 ms of extra delay margin without it (the
#: shipped Luenberger + placement: 50 deg and 16 ms with it), and on the 2 cm circle the predictor,
#: a linear model fed with the voltage less the friction feed-forward, runs ahead of a joint that
#: sticks at the reversals (0.32 mm RMS with it, 0.15 mm without, pure core). Not Kalman: see
#: configuration.uses_prediction.
PREDICTED_PAIRS: frozenset[tuple[str, str]] = frozenset({
    ("state_feedback_place", "derivative"), ("state_feedback_lq", "derivative"), ("state_feedback_place", "luenberger")})
#: Kalman: the report's 13 rad/s. 20 rad/s tracked the 2 cm circle to 0.30 mm in lockstep (13: 1.4 mm,
#: stick-slip with the Kalman filter's slow velocity) but lost it in real time on this machine (one
#: process, 20-28 % of the ticks missed: 11 mm RMS against 1.25 mm with 13) and overshot 10 % with
#: commands 3 ticks late.
DEFAULT_LQ_BANDWIDTH: dict[str, float] = {"derivative": 6.0, "luenberger": 10.0, "kalman": 13.0}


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
        raise DesignError(msg if msg.startswith(name) else f"{name} must be a number or two numbers "
                          f"(joint A, joint B), got {value!r}") from None


_num = design.design_number


_INPUT_NAMES = ("ref_position", "ref_velocity", "ref_acceleration", "position", "velocity")

# _PLAIN (observers): element types whose float() is exactly what storing them in a float64 array
# gives: the per-tick fast path of the input check; anything else takes the numpy path of old.


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only copy: the per-tick code works on float copies of the gains made at
    construction, so an in-place change of the array would be silently ignored; refuse it."""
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
                 bumpless_time_constant: float = 0.05, feedforward_lead: float | Sequence[float] = 0.0,
                 friction: FrictionCompensation | None = None, compiled: bool | None = None) -> None:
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
        self.friction = friction if (friction is not None and friction.enabled and self.feedforward) else None
        self.friction_voltage = np.zeros(2)  # friction feed-forward of the last call (V)
        self.dead_zone = _num("dead_zone", dead_zone, 0.0)
        if self.dead_zone >= self.voltage_limit:
            raise DesignError(f"dead_zone {self.dead_zone} V must be below voltage_limit {self.voltage_limit} V")
        self.dead_zone_threshold = _num("dead_zone_threshold", dead_zone_threshold, 0.0)
        self.bumpless_time_constant = _num("bumpless_time_constant", bumpless_time_constant, 0.0)
        self._decay = math.exp(-self.ts / self.bumpless_time_constant) if self.bumpless_time_constant > 0 else 0.0
        self.saturated = np.zeros(2, dtype=bool)
        self.unsaturated = np.zeros(2)  # output before clamping, after compensation (V)
        self.error = np.zeros(2)  # ref_position - position (rad)
        self._u = np.zeros(2)
        self._off0 = self._off1 = 0.0  # bumpless offset (V) per joint
        self._pending: tuple[float, float] | None = None
        self._offset_on = False
        self._row = np.zeros(2)  # scratch of the slow input path
        self._moving = (False, False)  # per joint: the reference of the last call moves (velocity or acceleration)

    # -- compiled kernel (_ccore.c: the same arithmetic on the gains computed here, bit for bit)
    @property
    def compiled(self) -> bool:
        """Whether ``compute`` runs in the compiled kernel."""
        return self._core is not None

    def _maybe_attach_core(self) -> None:
        if _want_compiled(self._compiled_wanted):
            law, coefficients = self._core_law()
            fr = self.friction
            friction = None if fr is None else (fr.static_v, fr.coulomb_v, fr.stribeck_velocity, fr.smoothing_velocity)
            base = (self.ts, self._gk, self._tau, self._lead, self.feedforward, friction, self.dead_zone,
                    self.dead_zone_threshold, self._decay, self.voltage_limit, TRACKING_DIRECTION_SMOOTHING)
            integrator = getattr(self, "integrator", None)
            arrays = (self.error, self.unsaturated, self.saturated, self._u, self.friction_voltage,
                      np.zeros(2) if integrator is None else integrator)
            self._core = _ccore.ControllerCore(self, law, base, coefficients, arrays)
            self._core_push()
            self.compute = self._core.compute  # instance attribute: the per-tick call goes straight to C

    def _core_law(self) -> tuple[str, tuple]:
        raise NotImplementedError

    def use_reference(self) -> None:
        """Detach the compiled kernel (its state carried over): from now on the Python reference."""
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
        """The kernel's slow path (unusual or non-finite inputs): the Python reference on the
        kernel's state, which is handed back afterwards (also when the reference raises)."""
        self._core_pull()
        try:
            return type(self).compute(self, *args)
        finally:
            self._core_push()

    # -- hooks (Python floats per joint)
    def _law(self, e0: float, e1: float, rv0: float, rv1: float, y0: float, y1: float,
             v0: float, v1: float) -> tuple[float, float]:
        """The control law (V) before feed-forward, compensation and clamping."""
        raise NotImplementedError

    def _post(self, e0: float, e1: float, us0: float, us1: float, un0: float, un1: float,
              s0: bool, s1: bool) -> None:
        """After clamping (integrator update): us = clamped, un = unclamped output, s = saturated."""

    def _bumpless(self, t0: float, t1: float, u0: float, u1: float) -> tuple[float, float]:
        """Make the first output equal the target t: default a decaying offset (returns the law)."""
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

    def feedforward_voltage(self, ref_velocity: np.ndarray, ref_acceleration: np.ndarray) -> np.ndarray:
        """u_ff = (tau acc + vel) / K (V), the inverse of K/(s (tau s + 1)) (new array)."""
        return (self.tau * np.asarray(ref_acceleration, float) + np.asarray(ref_velocity, float)) / self.gain_k

    def compute(self, ref_position: Sequence[float], ref_velocity: Sequence[float],
                ref_acceleration: Sequence[float], position: Sequence[float],
                velocity: Sequence[float]) -> np.ndarray:
        r0, r1, rv0, rv1, ra0, ra1, y0, y1, v0, v1 = self._inputs(
            ref_position, ref_velocity, ref_acceleration, position, velocity)
        e0 = r0 - y0
        e1 = r1 - y1
        self._moving = (rv0 != 0.0 or ra0 != 0.0, rv1 != 0.0 or ra1 != 0.0)
        u0, u1 = self._law(e0, e1, rv0, rv1, y0, y1, v0, v1)
        if self.feedforward:
            tau, gk, lead = self._tau, self._gk, self._lead
            # the reference velocity when this command acts on the motor (t + lead)
            w0 = rv0 + ra0 * lead[0]
            w1 = rv1 + ra1 * lead[1]
            u0 += (tau[0] * ra0 + w0) / gk[0]
            u1 += (tau[1] * ra1 + w1) / gk[1]
            fr = self.friction
            if fr is not None:
                # friction where the joint will be then: the estimated velocity carried over the lead
                # with the reference's acceleration (not the reference velocity: a joint that sticks
                # does not move at it, and the friction's falling branch is negative damping). While
                # the reference moves, in the direction it moves (w0, w1 above: its velocity then),
                # the full static friction when the joint is at rest (break-away at reversals)
                q0 = v0 + ra0 * lead[0]
                q1 = v1 + ra1 * lead[1]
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
        """The five (2,) inputs as ten Python floats (A, B of each), checked.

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
            for i in range(5):
                a, b = out[2 * i], out[2 * i + 1]
                if not (math.isfinite(a) and math.isfinite(b)):
                    raise ValueError(f"{_INPUT_NAMES[i]} must be finite, got {[a, b]}")
        return tuple(out)

    def _slow_input(self, i: int, val: Any) -> tuple[float, float]:
        """Anything but plain numbers / pairs of them: numpy's conversion, as the array path did."""
        buf = self._row
        try:
            n = len(val)
        except TypeError:  # a scalar: the same value for both joints
            n = 2
        try:
            if n != 2:
                raise ValueError
            buf[:] = val
        except (TypeError, ValueError):
            a = np.asarray(val, dtype=object)
            raise ValueError(f"{_INPUT_NAMES[i]} must have shape (2,) (joint A, joint B), "
                             f"got {val!r} (shape {a.shape})") from None
        return float(buf[0]), float(buf[1])

    @property
    def last_command(self) -> np.ndarray:
        return self._u


class PController(_Base):
    """u = Kp (r - y) (report 5.1; the report tried Kp = 3, 10, 15 V/rad)."""

    name = "p"

    def __init__(self, kp: float | Sequence[float], ts: float, model=None, **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        self.kp = _readonly(_gain2("kp", kp))
        if np.any(self.kp <= 0):
            raise DesignError(f"kp must be > 0 V/rad, got {self.kp.tolist()}")
        self._kp = _floats(self.kp)
        self._maybe_attach_core()

    def _core_law(self):
        return "p", (self._kp,)

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        kp = self._kp
        return kp[0] * e0, kp[1] * e1


class PVController(_Base):
    """u = Kp (r - y) - Kv omega (report 5.2, eq. 22); with feed-forward Kv (r_dot - omega) + u_ff.

    omega comes from the observer (the report's filtered derivative, 50 rad/s, damping 0.9); y is
    the measured angle (``uses_measurement``: the node passes the encoder angle of the tick). With
    no integral action the joint stops where the static friction holds it against Kp (r - y); a
    model-based estimate that runs ahead of a stuck joint (the report's Kalman filter, 0.7 deg
    with Coulomb friction) would stop it that much shorter.
    """

    name = "pv"
    #: the node passes the measured angle (joint_states of the same tick) as ``position``
    uses_measurement = True

    def __init__(self, kp: float | Sequence[float], kv: float | Sequence[float], ts: float,
                 model=None, **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        self.kp = _readonly(_gain2("kp", kp))
        self.kv = _readonly(_gain2("kv", kv))
        if np.any(self.kp <= 0):
            raise DesignError(f"kp must be > 0 V/rad, got {self.kp.tolist()}")
        self._kp = _floats(self.kp)
        self._kv = _floats(self.kv)
        self._maybe_attach_core()

    def _core_law(self):
        return "pv", (self._kp, self._kv)

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        kp, kv = self._kp, self._kv
        if self.feedforward:
            return kp[0] * e0 + (rv0 - v0) * kv[0], kp[1] * e1 + (rv1 - v1) * kv[1]
        return kp[0] * e0 + (-v0) * kv[0], kp[1] * e1 + (-v1) * kv[1]


class StateFeedbackController(_Base):
    """u = -Kx x - Ki xi with xi[k+1] = xi[k] + ts (r - y) (report 6, forward Euler).

    ``reference_mode='integral'`` (default, the report's structure): the reference enters
    only through the integrator, u = -Kx1 y - Kx2 omega - Ki xi (no proportional kick on
    steps).  ``reference_mode='error'``: u = Kx1 (r - y) + Kx2 (r_dot - omega) - Ki xi, which
    with ``feedforward`` tracks a smooth reference with zero error on the nominal model.
    ``feedforward`` requires ``reference_mode='error'``.

    Anti-windup (``anti_windup``): 'conditional' (default) freezes a joint's integrator while
    its output is saturated and the error would push it further into saturation;
    'back_calculation' feeds (u_sat - u) back into the integrator with gain
    ``back_calculation_gain`` (1/s); 'none'.

    ``integrator`` (rad s, (2,)) is the state: it is read at the start of every ``compute`` and
    written back at its end, so setting it in place takes effect at the next call.

    Reference jumps (``reference_mode='error'``): a reference that moves by more than
    ``reference_jump`` (rad) from where its previous value and velocity put it (a set point
    published by hand, not a timed path) would kick the output by Kx1 times the jump and overshoot
    (25 deg: 12-27 % with the report's gains); the jump is taken into the integrator instead
    (xi += Kx1 jump / Ki), so a set-point change is answered as in ``'integral'`` mode while a
    smooth reference is still tracked with the full state error. 0 = off.
    """

    name = "state_feedback"

    def __init__(self, kx: Sequence[float] | np.ndarray, ki: float | Sequence[float], ts: float,
                 model=None, *, reference_mode: str = "integral", anti_windup: str = "conditional",
                 back_calculation_gain: float = 20.0, integrator_deadband: float = 0.0,
                 integrator_deadband_tracking: float | None = None,
                 reference_jump: float = math.radians(0.5), **kw: Any) -> None:
        super().__init__(ts, model, **kw)
        kx_arr = np.asarray(kx, dtype=float)
        if kx_arr.shape == (2,):
            kx_arr = np.vstack([kx_arr, kx_arr])  # same gains on both joints
        if kx_arr.shape != (2, 2) or not np.isfinite(kx_arr).all():
            raise DesignError(f"kx must be [Kx1, Kx2] or per joint [[..], [..]] (finite), got {kx!r}")
        self.kx = _readonly(kx_arr)  # rows: joints; columns: [V/rad, V s/rad]
        self.ki = _readonly(_gain2("ki", ki))
        if np.any(self.ki == 0):
            raise DesignError("ki must be non-zero (use 'p' or 'pv' for no integral action)")
        if reference_mode not in ("integral", "error"):
            raise DesignError(f"reference_mode must be 'integral' or 'error', got {reference_mode!r}")
        if self.feedforward and reference_mode != "error":
            raise DesignError("feedforward needs reference_mode='error' (with 'integral' the "
                              "reference only enters through the integrator)")
        if anti_windup not in ("conditional", "back_calculation", "none"):
            raise DesignError(f"anti_windup must be 'conditional', 'back_calculation' or 'none', got {anti_windup!r}")
        self.reference_mode = reference_mode
        self.anti_windup = anti_windup
        self.back_calculation_gain = _num("back_calculation_gain", back_calculation_gain, 0.0)
        self.integrator_deadband = _num("integrator_deadband", integrator_deadband, 0.0)
        self.integrator_deadband_tracking = (self.integrator_deadband if integrator_deadband_tracking is None else
                                             _num("integrator_deadband_tracking", integrator_deadband_tracking, 0.0))
        self.reference_jump = _num("reference_jump", reference_jump, 0.0)
        self._reference_prev: tuple[float, float, float, float] | None = None  # r_A, r_B, w_A, w_B
        self.integrator = np.zeros(2)  # xi (rad s)
        self._k1 = _readonly(self.kx[:, 0])
        self._k2 = _readonly(self.kx[:, 1])
        self._neg_ki = _readonly(-self.ki)
        self._k1f = _floats(self._k1)
        self._k2f = _floats(self._k2)
        self._kif = _floats(self.ki)
        self._xi = [0.0, 0.0]  # the integrator during one compute
        self._maybe_attach_core()

    def _core_law(self):
        aw = ("conditional", "back_calculation", "none").index(self.anti_windup)
        return "sf", (self._k1f, self._k2f, self._kif, self.reference_mode == "integral", aw,
                      self.back_calculation_gain, self.integrator_deadband, self.reference_jump,
                      self.integrator_deadband_tracking)

    def _reset_extra(self) -> None:
        self.integrator[:] = 0.0
        self._reference_prev = None

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0),
              last_command: Sequence[float] = (0.0, 0.0)) -> None:
        super().reset(position, velocity, last_command)
        # until a reference comes, the loop holds where it is
        self._reference_prev = (float(position[0]), float(position[1]), 0.0, 0.0)
        self._core_push()

    def compute(self, ref_position: Sequence[float], ref_velocity: Sequence[float],
                ref_acceleration: Sequence[float], position: Sequence[float],
                velocity: Sequence[float]) -> np.ndarray:
        if self.reference_mode == "error" and self.reference_jump > 0.0:
            self._absorb_reference_jump(ref_position, ref_velocity)
        return super().compute(ref_position, ref_velocity, ref_acceleration, position, velocity)

    def _absorb_reference_jump(self, ref_position: Sequence[float], ref_velocity: Sequence[float]) -> None:
        """Take a jump of the reference into the integrator (see the class docstring). Inputs that
        are not two finite numbers each change nothing here (``compute`` refuses them)."""
        try:
            r0, r1 = float(ref_position[0]), float(ref_position[1])
            w0, w1 = float(ref_velocity[0]), float(ref_velocity[1])
        except (TypeError, ValueError, IndexError, KeyError):
            return
        if not (math.isfinite(r0) and math.isfinite(r1) and math.isfinite(w0) and math.isfinite(w1)):
            return
        prev, self._reference_prev = self._reference_prev, (r0, r1, w0, w1)
        if prev is None:
            return
        ts, thr = self.ts, self.reference_jump
        d0 = r0 - (prev[0] + ts * prev[2])
        d1 = r1 - (prev[1] + ts * prev[3])
        if abs(d0) > thr:
            self.integrator[0] += self._k1f[0] * d0 / self._kif[0]
        if abs(d1) > thr:
            self.integrator[1] += self._k1f[1] * d1 / self._kif[1]

    def _law(self, e0, e1, rv0, rv1, y0, y1, v0, v1):
        k1, k2, ki = self._k1f, self._k2f, self._kif
        xi = self._xi
        xi[0], xi[1] = self.integrator.tolist()
        if self.reference_mode == "integral":
            return (-(k1[0] * y0 + k2[0] * v0) - ki[0] * xi[0],
                    -(k1[1] * y1 + k2[1] * v1) - ki[1] * xi[1])
        if self.feedforward:
            return ((k1[0] * e0 + (rv0 - v0) * k2[0]) - ki[0] * xi[0],
                    (k1[1] * e1 + (rv1 - v1) * k2[1]) - ki[1] * xi[1])
        return ((k1[0] * e0 + (-v0) * k2[0]) - ki[0] * xi[0],
                (k1[1] * e1 + (-v1) * k2[1]) - ki[1] * xi[1])

    def _bumpless(self, t0, t1, u0, u1):
        # u = rest - Ki xi: choose xi so that u equals target now (exact; no decaying offset)
        xi, ki = self._xi, self._kif
        xi[0] += (u0 - t0) / ki[0]
        xi[1] += (u1 - t1) / ki[1]
        self._off0 = self._off1 = 0.0
        return t0, t1

    def _post(self, e0, e1, us0, us1, un0, un1, s0, s1):
        db, dbt = self.integrator_deadband, self.integrator_deadband_tracking
        moving = self._moving
        if db > 0.0 or dbt > 0.0:  # the deadband at a set point, or the one while the reference moves
            if abs(e0) < (dbt if moving[0] else db):
                e0 = 0.0
            if abs(e1) < (dbt if moving[1] else db):
                e1 = 0.0
        xi, ts = self._xi, self.ts
        aw = self.anti_windup
        if aw == "conditional":
            # integrating e changes u by -Ki e ts: skip where saturated and that pushes further out
            ki = self._kif
            if s0 and (-ki[0] * e0) * un0 > 0.0:
                e0 = 0.0
            if s1 and (-ki[1] * e1) * un1 > 0.0:
                e1 = 0.0
            x0 = xi[0] + e0 * ts
            x1 = xi[1] + e1 * ts
        elif aw == "back_calculation":
            # u_i' = -Ki e + kb (u_sat - u): xi' = e - kb (u_sat - u) / Ki
            ki, kb = self._kif, self.back_calculation_gain
            x0 = xi[0] + (e0 - ((us0 - un0) * kb) / ki[0]) * ts
            x1 = xi[1] + (e1 - ((us1 - un1) * kb) / ki[1]) * ts
        else:
            x0 = xi[0] + e0 * ts
            x1 = xi[1] + e1 * ts
        integ = self.integrator
        integ[0] = x0
        integ[1] = x1


# ============================================================================ factories
def _split_params(params: Mapping[str, Any] | None, allowed: set[str], what: str) -> dict[str, Any]:
    if params is None:
        return {}
    if not isinstance(params, Mapping):
        raise DesignError(f"{what} parameters must be a mapping, got {type(params).__name__}")
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise DesignError(f"unknown {what} parameter(s) {unknown}; allowed: {sorted(allowed)}")
    return dict(params)


_COMMON = {"voltage_limit", "feedforward", "dead_zone", "dead_zone_threshold", "bumpless_time_constant",
           "check_discrete", "feedforward_lead", "friction_static", "friction_coulomb", "friction_stribeck_velocity",
           "friction_smoothing", "friction"}
#: configure / ROS name -> FrictionCompensation field (the MPC's names, mpc_runtime.FRICTION_PARAMETERS)
FRICTION_KEYS = {"friction_static": "static_v", "friction_coulomb": "coulomb_v",
                 "friction_stribeck_velocity": "stribeck_velocity", "friction_smoothing": "smoothing_velocity"}
#: Friction feed-forward of the linear controllers by default (with ``feedforward``): the simulator's
#: curve, as the MPC's (0.25 V at rest falling to 0 at 0.1 rad/s; ``friction_static`` 0 = off).
FRICTION_DEFAULTS: dict[str, float] = {"friction_static": report.DEAD_ZONE_V}


def _per_joint(models: tuple[ServoModel, ServoModel], fn):
    """[fn(model_A), fn(model_B)], designing once when both joints share the model."""
    first = fn(models[0])
    return [first, first if models[1] == models[0] else fn(models[1])]


def _rate(rate: float) -> float:
    r = _num("rate", rate, 0.0, lo_open=True)
    return 1.0 / r


def _check_discrete(models: tuple[ServoModel, ServoModel], ts: float, kx: np.ndarray, ki: np.ndarray,
                    what: str) -> None:
    """Refuse gains whose sampled loop (computation + plant delay, exact state) is unstable."""
    for j, m in enumerate(models):
        z = analysis.discrete_closed_loop_poles(m, ts, kx[j], float(ki[j]))
        if not np.all(np.abs(z) < 1.0):
            raise DesignError(f"{what}: unstable at {1.0 / ts:g} Hz with the one-sample computation delay "
                              f"and the {m.delay * 1e3:g} ms plant delay (max |z| = {np.abs(z).max():.4f})")


def make_controller(name: str, params: Mapping[str, Any] | None = None,
                    model: ServoModel | Sequence[ServoModel] | None = None, rate: float = 1000.0,
                    observer: str | None = None):
    """Build a controller by name (:data:`CONTROLLER_NAMES`) at ``rate`` (Hz).

    Parameters (all optional; common: voltage_limit, feedforward, dead_zone, dead_zone_threshold,
    bumpless_time_constant, check_discrete):

    * 'p': kp (V/rad, default 10);
    * 'pv': kp, kv (V/rad, V s/rad) or peak_time, overshoot (s, %) (default 0.3 s, 0.2 %: report 5.2);
    * 'state_feedback_place': poles (3 rad/s values; default per ``observer`` as report 6.1-6.3)
      or kx, ki; method ('acker' | 'place'); reference_mode; anti_windup; back_calculation_gain;
    * 'state_feedback_lq': r (default per observer: 10 / 1 / 5), q (default I3), and either
      bandwidth (closed-loop r -> y, rad/s; default per observer 6 / 10 / 13, the report's "cutoff
      frequency"; 0 for the plain LQ design) or alpha (degree of stability, rad/s; 0 = the plain LQ design); and the above.

    dead_zone, dead_zone_threshold and (state feedback) integrator_deadband default to
    :data:`STICTION_DEFAULTS`.  ``observer`` (or params['observer']) picks the report's defaults for the state-feedback
    designs (default 'kalman').  The designs are checked continuous (closed-loop poles) and, unless
    check_discrete is False, sampled at ``rate`` with the loop delays.  Any problem raises
    :class:`DesignError` naming it.  The controller node builds them through their plugins
    (:mod:`pantograph_control.builtin_plugins`), which call the same builders.
    """
    if not isinstance(name, str) or name not in CONTROLLER_NAMES:
        raise DesignError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLER_NAMES)}")
    return _BUILDERS[name](name, params, model, rate, observer)


def _prepare(name: str, params: Mapping[str, Any] | None, model, rate: float, observer: str | None):
    """What every linear law shares: the models, the period, the observer the defaults are for,
    the stiction and friction defaults and the feed-forward lead."""
    if not isinstance(params, (Mapping, type(None))):
        raise DesignError(f"controller parameters must be a mapping, got {type(params).__name__}")
    models = as_joint_models(model)
    ts = _rate(rate)
    p = dict(params or {})
    obs = observer if observer is not None else p.pop("observer", None)
    p.pop("observer", None)
    if obs is None:
        obs = "kalman"
    if obs not in OBSERVER_NAMES:
        raise DesignError(f"unknown observer {obs!r}; valid: {', '.join(OBSERVER_NAMES)}")
    for key in ("dead_zone", "dead_zone_threshold"):
        p.setdefault(key, STICTION_DEFAULTS[key])
    # P and PV stay the report's laws; the derivative observer's velocity lags ~2 zeta / cutoff (36 ms),
    # longer than the compensation looks ahead, so with it the friction is not compensated by default
    if name.startswith("state_feedback") and obs != "derivative":
        for key, value in FRICTION_DEFAULTS.items():
            p.setdefault(key, value)
    p.setdefault("friction_static", 0.0)
    friction_fields = {FRICTION_KEYS[k]: p.pop(k) for k in list(p) if k in FRICTION_KEYS}
    try:
        p["friction"] = FrictionCompensation(**friction_fields)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name}: {exc}") from None
    if "feedforward_lead" not in p:
        p["feedforward_lead"] = [ts + m.delay for m in models]
    return models, ts, p, obs


def build_p(name: str, params: Mapping[str, Any] | None, model=None, rate: float = 1000.0,
            observer: str | None = None) -> "PController":
    """The P controller (report 5.1): kp [V/rad] (default 10)."""
    models, ts, p, _ = _prepare(name, params, model, rate, observer)
    p = _split_params(p, _COMMON | {"kp"}, "p controller")
    check = bool(p.pop("check_discrete", True))
    kp = _gain2("kp", p.pop("kp", 10.0))
    for j, m in enumerate(models):
        design.design_p(float(kp[j]), m)
    if check:
        _check_discrete(models, ts, np.column_stack([kp, np.zeros(2)]), np.zeros(2), "P controller")
    return PController(kp, ts, models, **p)


def build_pv(name: str, params: Mapping[str, Any] | None, model=None, rate: float = 1000.0,
             observer: str | None = None) -> "PVController":
    """The PV controller (report 5.2): kp, kv, or peak_time and overshoot (default 0.3 s, 0.2 %)."""
    models, ts, p, _ = _prepare(name, params, model, rate, observer)
    # (the derivative filter of the report's PV is the 'derivative' observer's cutoff)
    p = _split_params(p, _COMMON | {"kp", "kv", "peak_time", "overshoot"}, "pv controller")
    check = bool(p.pop("check_discrete", True))
    if ("kp" in p) != ("kv" in p):
        raise DesignError("pv controller: give both kp and kv, or neither (then peak_time/overshoot)")
    if "kp" in p:
        if "peak_time" in p or "overshoot" in p:
            raise DesignError("pv controller: give either kp/kv or peak_time/overshoot, not both")
        kp, kv = _gain2("kp", p.pop("kp")), _gain2("kv", p.pop("kv"))
        for j, m in enumerate(models):
            design.pv_from_gains(float(kp[j]), float(kv[j]), m)
    else:
        tp = p.pop("peak_time", 0.3)
        po = p.pop("overshoot", 0.2)
        ds = _per_joint(models, lambda m: design.design_pv(tp, po, m))
        kp = np.array([d.kp for d in ds])
        kv = np.array([d.kv for d in ds])
    if check:
        _check_discrete(models, ts, np.column_stack([kp, kv]), np.zeros(2), "PV controller")
    return PVController(kp, kv, ts, models, **p)


def build_state_feedback(name: str, params: Mapping[str, Any] | None, model=None, rate: float = 1000.0,
                         observer: str | None = None) -> "StateFeedbackController":
    """State feedback with integral action (report 6): by pole placement
    (``state_feedback_place``) or LQ (``state_feedback_lq``), or from given gains kx, ki."""
    models, ts, p, obs = _prepare(name, params, model, rate, observer)
    sf_keys = _COMMON | {"kx", "ki", "method", "reference_mode", "anti_windup", "back_calculation_gain",
                         "integrator_deadband", "integrator_deadband_tracking", "reference_jump"}
    if name == "state_feedback_place":
        p = _split_params(p, sf_keys | {"poles"}, "state_feedback_place controller")
    else:
        p = _split_params(p, sf_keys | {"q", "r", "alpha", "bandwidth"}, "state_feedback_lq controller")
    check = bool(p.pop("check_discrete", True))
    p.setdefault("integrator_deadband", STICTION_DEFAULTS["integrator_deadband"])
    p.setdefault("integrator_deadband_tracking", TRACKING_INTEGRATOR_DEADBAND[obs])
    runtime = {k: v for k, v in p.items() if k not in {"kx", "ki", "method", "poles", "q", "r", "alpha", "bandwidth"}}
    StateFeedbackController([1.0, 1.0], -1.0, ts, models, **runtime)  # cheap check of the runtime options first
    if "kx" in p or "ki" in p:
        if "kx" not in p or "ki" not in p:
            raise DesignError(f"{name}: give both kx and ki, or neither")
        if {"poles", "q", "r", "alpha", "bandwidth"} & set(p):
            raise DesignError(f"{name}: give either gains (kx, ki) or design parameters, not both")
        kx_in, ki_in = p.pop("kx"), p.pop("ki")
        try:
            kx = np.asarray(kx_in, dtype=float)
            kx = np.vstack([kx, kx]) if kx.shape == (2,) else kx
        except (TypeError, ValueError):
            raise DesignError(f"kx must be numeric, got {kx_in!r}") from None
        if kx.shape != (2, 2):
            raise DesignError(f"kx must be [Kx1, Kx2] or per joint, got shape {kx.shape}")
        ki = _gain2("ki", ki_in)
        for j, m in enumerate(models):
            design.state_feedback_from_gains(kx[j], float(ki[j]), m)
        p.pop("method", None)
    elif name == "state_feedback_place":
        poles = p.pop("poles", DEFAULT_STATE_FEEDBACK_POLES[obs])
        method = p.pop("method", "acker")
        ds = _per_joint(models, lambda m: design.design_state_feedback_place(poles, m, method=method))
        kx = np.vstack([d.kx for d in ds])
        ki = np.array([d.ki for d in ds])
    else:
        if "method" in p and p.pop("method") != "lq":
            raise DesignError("state_feedback_lq: method can only be 'lq'")
        r = p.pop("r", DEFAULT_LQ_R[obs])
        q = p.pop("q", None)
        if "alpha" in p:
            if "bandwidth" in p:
                raise DesignError("state_feedback_lq: give alpha or bandwidth, not both")
            alpha, bw = p.pop("alpha"), None
        else:
            alpha, bw = 0.0, p.pop("bandwidth", DEFAULT_LQ_BANDWIDTH[obs])
            bw = None if bw in (None, 0, 0.0) else bw
        ds = _per_joint(models, lambda m: design.design_state_feedback_lq(r, q, m, alpha=alpha, bandwidth=bw))
        kx = np.vstack([d.kx for d in ds])
        ki = np.array([d.ki for d in ds])
    if check:
        _check_discrete(models, ts, kx, ki, name)
    ctrl = StateFeedbackController(kx, ki, ts, models, **p)
    ctrl.name = name
    return ctrl



_BUILDERS = {"p": build_p, "pv": build_pv, "state_feedback_place": build_state_feedback,
             "state_feedback_lq": build_state_feedback}


def make_observer(name: str, params: Mapping[str, Any] | None = None,
                  model: ServoModel | Sequence[ServoModel] | None = None, rate: float = 1000.0) -> Observer:
    """Build an observer by name (:data:`OBSERVER_NAMES`) at ``rate`` (Hz).

    * 'derivative': cutoff (rad/s, default 50), damping (0.9), method ('tustin' | 'zoh');
    * 'luenberger': poles (default (-400, -100) rad/s, report 6.2.1) or gain (continuous L), or
      method='lq' with q (default 50) and r (default 1) (LQ duality, report 6.2.2);
      delay_compensation (default True);
    * 'kalman': q (default 50), r (default 0.1), noise ('continuous' | 'discrete'),
      steady_state (False), delay_compensation (True).
    """
    if not isinstance(name, str) or name not in OBSERVER_NAMES:
        raise DesignError(f"unknown observer {name!r}; valid: {', '.join(OBSERVER_NAMES)}")
    return _OBSERVER_BUILDERS[name](params, model, rate)


def build_derivative(params: Mapping[str, Any] | None, model=None, rate: float = 1000.0) -> Observer:
    """The filtered-derivative observer: cutoff [rad/s], damping, method."""
    p = _split_params(params, {"cutoff", "damping", "method"}, "derivative observer")
    return DerivativeObserver(_rate(rate), **p)


def build_luenberger(params: Mapping[str, Any] | None, model=None, rate: float = 1000.0) -> Observer:
    """The Luenberger observer: poles, gain, or method 'lq' with q and r (report 6.2)."""
    ts = _rate(rate)
    p = _split_params(params, {"poles", "gain", "method", "q", "r", "delay_compensation",
                               "dead_zone", "stiction_velocity", "friction_stribeck_velocity"},
                      "luenberger observer")
    for key, value in OBSERVER_FRICTION.items():
        p.setdefault(key, value)
    method = p.pop("method", "place")
    if method not in ("place", "acker", "lq"):
        raise DesignError(f"luenberger method must be 'place' or 'lq', got {method!r}")
    if method == "lq":
        if "poles" in p or "gain" in p:
            raise DesignError("luenberger method 'lq' takes q and r, not poles or gain")
        m0 = as_joint_models(model)[0]
        d = design.design_luenberger_lq(p.pop("q", 50.0), p.pop("r", 1.0), m0)
        return LuenbergerObserver(ts, model, poles=None, gain=d.gain, **p)
    if "q" in p or "r" in p:
        raise DesignError("luenberger q and r need method='lq'")
    if "gain" in p:
        if "poles" in p:
            raise DesignError("luenberger: give poles or gain, not both")
        return LuenbergerObserver(ts, model, poles=None, gain=p.pop("gain"), **p)
    return LuenbergerObserver(ts, model, poles=p.pop("poles", (-400.0, -100.0)), **p)


def build_kalman(params: Mapping[str, Any] | None, model=None, rate: float = 1000.0) -> Observer:
    """The Kalman observer (report 6.3): q, r, noise, steady_state, delay_compensation, band_gain,
    band_velocity. ``band_gain`` defaults to on (:data:`KALMAN_BAND_GAIN`) where it applies: the
    steady-state filter with the friction model."""
    p = _split_params(params, {"q", "r", "noise", "steady_state", "delay_compensation", "band_gain", "band_velocity",
                               "dead_zone", "stiction_velocity", "friction_stribeck_velocity"}, "kalman observer")
    for key, value in OBSERVER_FRICTION.items():
        p.setdefault(key, value)
    # the filter starts at the steady-state covariance, so propagating P changes nothing
    # (1.5e-16 rad over a closed-loop run, bench/bench_core.py) and costs 2.5x the update
    p.setdefault("steady_state", True)
    if "band_gain" not in p:
        p["band_gain"] = (KALMAN_BAND_GAIN and bool(p["steady_state"]) and float(p["dead_zone"]) > 0.0
                          and float(p["friction_stribeck_velocity"]) > 0.0)
    return KalmanObserver(_rate(rate), model, **p)


_OBSERVER_BUILDERS = {"derivative": build_derivative, "luenberger": build_luenberger, "kalman": build_kalman}
