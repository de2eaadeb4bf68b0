"""The controller node's pure loop logic.

Plausibility, reference extrapolation, motor-stop detection, command latency, the dead-time
predictor's input, the controller/state schedule and the loop-health judgement of the latency and
the MPC (DESIGN section 3; no ROS import).

Stamps and periods in ns unless named otherwise, times in s, angles in rad, velocities in rad/s,
voltages in V. :mod:`pantograph_control.controller_node` is the wiring around it.
"""
from __future__ import annotations

import bisect
import collections
import math

import numpy as np

from pantograph_common.node_qos import MAX_JOINT_ANGLE

from .configuration import uses_prediction
from .friction import without_compensation
from .model import DeadTimePredictor

#: Largest plausible joint velocity in an estimate / reference [rad/s] (the joints stay below
#: ~60 rad/s at 10 V); angles: node_qos.MAX_JOINT_ANGLE.
MAX_VELOCITY = 1e3

#: Parameters applied without rebuilding the controller (no design depends on them).
MONITORING_PARAMETERS = ("state_publish_rate",)
#: Upper bound of ``state_publish_rate`` [Hz] (the ``rate`` parameter's).
MAX_STATE_PUBLISH_RATE = 2000.0

#: How long 0 V must be applied on both joints, while the controller commands a voltage, before
#: the controller takes the motors as stopped by the driver and restarts from 0 V [s]: longer than
#: the command latency real time brings (a late command shows as the previous 0 V for a few ticks),
#: shorter than the driver's command watchdog (20 ms) so that a stop is not ridden out wound up.
STOP_DETECTION_TIME = 0.01
STOP_DETECTION_NS = round(STOP_DETECTION_TIME * 1e9)

#: Most driver ticks one estimate may stand for in the predictor's history (a longer gap of the
#: stamps is a stall: the whole history is then the last voltage).
MAX_PREDICTOR_GAP = 100

#: Commands remembered to match the applied voltage with the command it came from (the latency
#: measurement): 50 ticks, more than the driver's command age limit at 1 kHz.
LATENCY_HISTORY = 50
#: Share of the design's delay margin the measured extra latency (p99 over a diagnostics period)
#: may take before the controller warns.
LATENCY_MARGIN_SHARE = 0.5
#: Share of MPC solves falling back to the LQ law (per diagnostics period) before it warns.
FALLBACK_SHARE = 0.01

#: Longest time a reference is carried forward with its velocity and acceleration [s]: 4 periods of
#: the trajectory generator's 200 Hz (a reference stream that stopped is then held, not
#: extrapolated).
MAX_EXTRAPOLATION = 0.02
#: Longest time between two references the loop interpolates across [ns] (longer: the first
#: carried forward, :func:`reference_at`): a reference the ik could not send ahead (off its timed
#: path for a moment) comes ``reference_lead`` before the next one, 30 ms at its default.
MAX_INTERPOLATION_NS = 50_000_000
#: A gap between two estimates [s] after which the reference held from before is stale
#: (controller_node's module docstring).
ESTIMATE_GAP = 0.25


def state_period_ns(rate) -> int:
    """Return the controller/state period [ns] of ``state_publish_rate`` [Hz]; 0 = every tick.

    ValueError naming the parameter for a non-number, NaN, a negative or a rate above
    MAX_STATE_PUBLISH_RATE (the descriptor's range, checked again here: a NaN passes a range).
    """
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise ValueError(f"state_publish_rate must be a number [Hz], got {rate!r}") from None
    if not (math.isfinite(value) and 0.0 <= value <= MAX_STATE_PUBLISH_RATE):
        raise ValueError(f"state_publish_rate must be in [0, {MAX_STATE_PUBLISH_RATE:g}] Hz "
                         f"(0 = every tick), got {value}")
    return round(1e9 / value) if value > 0.0 else 0


def plausible(position, velocity) -> bool:
    """Return whether angles and velocities are plausible.

    Whether angles and velocities are within what the linkage can do (MAX_JOINT_ANGLE,
    MAX_VELOCITY).
    """
    return (abs(position[0]) <= MAX_JOINT_ANGLE and abs(position[1]) <= MAX_JOINT_ANGLE
            and abs(velocity[0]) <= MAX_VELOCITY and abs(velocity[1]) <= MAX_VELOCITY)


def reference_at(reference: tuple, reference_stamp: int, stamp: int) -> tuple:
    """Return the reference carried forward to the estimate's stamp ``stamp`` [ns].

    The trajectory generator publishes at its own rate (200 Hz) below the loop's, so between two
    references the position goes on with its velocity and acceleration (q + v dt + a dt^2 / 2,
    v + a dt). A reference older than MAX_EXTRAPOLATION, newer than the estimate or unstamped
    (``reference_stamp`` 0: a user's set-point) is used as it is.
    """
    position, velocity, acceleration = reference
    dt = (stamp - reference_stamp) * 1e-9
    if not 0.0 < dt <= MAX_EXTRAPOLATION or reference_stamp <= 0:
        return position, velocity, acceleration
    return (position + dt * (velocity + (0.5 * dt) * acceleration), velocity + dt * acceleration,
            acceleration)


#: References a :class:`ReferenceTrack` keeps: the ik's ``reference_lead`` (25 ms) at the
#: generator's 200 Hz and the loop's own lead (a tick and the model's delay) with room to spare.
REFERENCE_HISTORY = 10


class ReferenceTrack:
    """The joint references received, by the stamps they are valid for; the reference at a time.

    The ik stamps a reference on the generator's timed path ahead of the loop (its
    ``reference_lead``), so the controller has the references either side of the time its command
    acts: between two of them (at most MAX_INTERPOLATION apart) the cubic Hermite through both
    positions and velocities, the acceleration linear between them -- a corner comes from the
    references on both sides of it instead of from the one before it carried forward across it.
    After the newest, the newest carried forward (:func:`reference_at`); before the oldest kept,
    the oldest as it is. A reference replaces those stamped at or after it (a path stopped or left:
    what was sent ahead no longer holds); an unstamped one (0: a user's set point, held as it is)
    replaces them all.
    """

    def __init__(self) -> None:
        self._stamps: collections.deque = collections.deque(maxlen=REFERENCE_HISTORY)
        self._references: collections.deque = collections.deque(maxlen=REFERENCE_HISTORY)

    @property
    def latest(self) -> tuple | None:
        """The newest reference (position, velocity, acceleration), None before the first."""
        return self._references[-1] if self._references else None

    @property
    def latest_stamp(self) -> int:
        """The newest reference's stamp [ns] (0: none, or unstamped)."""
        return self._stamps[-1] if self._stamps else 0

    def add(self, stamp: int, reference: tuple) -> None:
        """Take ``reference`` (position, velocity, acceleration arrays) valid at ``stamp`` [ns]."""
        stamps, references = self._stamps, self._references
        if stamp <= 0:
            stamps.clear()
            references.clear()
        while stamps and stamps[-1] >= stamp:
            stamps.pop()
            references.pop()
        stamps.append(stamp)
        references.append(reference)

    def hold(self, position: np.ndarray) -> None:
        """Start afresh, holding ``position`` (unstamped, at rest)."""
        self.add(0, (np.array(position, float), np.zeros(2), np.zeros(2)))

    def at(self, stamp: int) -> tuple:
        """Return the reference (position, velocity, acceleration) at ``stamp`` [ns]."""
        stamps = self._stamps
        i = bisect.bisect_right(stamps, stamp) - 1
        if i < 0:
            return self._references[0]
        if i + 1 == len(stamps) or stamps[i] <= 0:
            return reference_at(self._references[i], stamps[i], stamp)
        t0, t1 = stamps[i], stamps[i + 1]
        if t1 - t0 > MAX_INTERPOLATION_NS:
            return reference_at(self._references[i], t0, stamp)
        return hermite(self._references[i], self._references[i + 1], (t1 - t0) * 1e-9,
                       (stamp - t0) / (t1 - t0))

    def ahead(self, stamp: int, lead_ns: tuple) -> tuple:
        """Return the reference each joint is to be at when the command computed now acts on it.

        At ``stamp`` + that joint's lead [ns] (the dead-time predictor's, or the law's
        feed-forward lead).
        """
        lead_a, lead_b = lead_ns
        ahead = self.at(stamp + lead_a)
        if lead_b == lead_a:
            return ahead
        other = self.at(stamp + lead_b)
        return tuple(np.array([a[0], b[1]]) for a, b in zip(ahead, other))


def hermite(first: tuple, second: tuple, h: float, f: float) -> tuple:
    """Return the reference the fraction ``f`` of the way from ``first`` to ``second`` (h s on).

    Cubic Hermite interpolation of the positions with the velocities as slopes; the acceleration
    linear between the two. Each reference is (position, velocity, acceleration), (2,) each; so is
    the result (new arrays). Written in Python floats per joint: numpy's dispatch on (2,) arrays
    cost three times the arithmetic (16 against 5 us a call), twice a tick.
    """
    f2 = f * f
    f3 = f2 * f
    h00, h10, h01, h11 = 2 * f3 - 3 * f2 + 1, (f3 - 2 * f2 + f) * h, 3 * f2 - 2 * f3, (f3 - f2) * h
    d00, d10, d11 = (6 * f2 - 6 * f) / h, 3 * f2 - 4 * f + 1, 3 * f2 - 2 * f
    qa0, qb0 = first[0].tolist()
    va0, vb0 = first[1].tolist()
    aa0, ab0 = first[2].tolist()
    qa1, qb1 = second[0].tolist()
    va1, vb1 = second[1].tolist()
    aa1, ab1 = second[2].tolist()
    return (np.array((h00 * qa0 + h10 * va0 + h01 * qa1 + h11 * va1,
                      h00 * qb0 + h10 * vb0 + h01 * qb1 + h11 * vb1)),
            np.array((d00 * (qa0 - qa1) + d10 * va0 + d11 * va1,
                      d00 * (qb0 - qb1) + d10 * vb0 + d11 * vb1)),
            np.array((aa0 + f * (aa1 - aa0), ab0 + f * (ab1 - ab0))))


class StopDetector:
    """Detect a stop of the motors by the driver while the controller commands a voltage.

    Whether the driver has stopped powering the motors (disabled, e-stopped, command watchdog)
    although the controller commands a voltage: 0 V applied on both joints for at least
    STOP_DETECTION_TIME by the estimates' stamps (counted from the last command sent, when the
    estimates stopped meanwhile) while the last command was not 0 V.

    A shorter run of 0 V is the applied voltage lagging the command (a late or lost command,
    the restart's own first 0 V still on its way): restarting then would reset the controller
    on every tick the lag lasts. Counts one ``restarts_from_0V`` in ``counters`` per stop; while
    the stop lasts the controller is restarted again every STOP_DETECTION_TIME (no wind-up).
    """

    def __init__(self, counters: dict) -> None:
        self.counters = counters
        # stamp [ns] since which 0 V is applied while commanding
        self.zero_since: int | None = None
        self.stopped = False  # a stop of the motors is being ridden out (counted once)

    def check(self, stamp: int, applied, last_u, answered_ns: int | None) -> bool:
        """Return whether the motors are stopped at ``stamp`` [ns].

        Return whether the motors are stopped at ``stamp`` [ns] (``applied``: the applied voltage,
        ``last_u``: the last command, ``answered_ns``: its stamp).
        """
        if applied[0] != 0.0 or applied[1] != 0.0:
            self.zero_since = None
            self.stopped = False
            return False
        if last_u[0] == 0.0 and last_u[1] == 0.0:
            return False
        if self.zero_since is None or stamp < self.zero_since:
            # 0 V may have been applied since the last command this controller sent (estimates
            # that stopped for a while: a restarted observer, a stalled process)
            self.zero_since = min(stamp, answered_ns) if answered_ns is not None else stamp
        if stamp - self.zero_since < STOP_DETECTION_NS:
            return False
        self.zero_since = stamp
        if not self.stopped:
            self.stopped = True
            self.counters["restarts_from_0V"] += 1
        return True


class CommandLatency:
    """The loop's command latency, measured end to end.

    ``sent`` holds the last commands: ((u_A, u_B), the friction feed-forward they carry, stamp
    ns); the predictor's linear part (friction.without_compensation) reads them too. When the
    applied voltage (joint_states ``effort``) changes to a value the controller sent, at the
    first tick that value was sent (a change point of the commands, so that a held command is
    not matched late), the time from that command's stamp to this tick, less the one tick the
    designs assume (DESIGN section 3), is the extra latency [ns]. Slew-limited or clamped
    voltages match no command: not measured.
    """

    def __init__(self, period_ns: int) -> None:
        self.sent: collections.deque = collections.deque(maxlen=LATENCY_HISTORY)
        self.period_ns = period_ns
        self.last_applied = (0.0, 0.0)
        self.samples: list[int] = []  # extra latency [ns] measured since the last take()

    def observe(self, stamp: int, applied) -> None:
        a0, a1 = applied[0], applied[1]
        if (a0, a1) == self.last_applied:
            return
        self.last_applied = (a0, a1)
        sent = self.sent
        for i in range(len(sent) - 1, 0, -1):
            u, _, s_ns = sent[i]
            if u == (a0, a1):
                if sent[i - 1][0] != u:
                    self.samples.append(stamp - s_ns - self.period_ns)
                return

    def take(self) -> list[int]:
        """Return the samples measured since the last call, and start afresh."""
        samples, self.samples = self.samples, []
        return samples


def feedforward_lead_ns(controller) -> tuple[int, int] | None:
    """Return the lead [ns] of each joint at which ``controller`` wants its feed-forward reference.

    None for a law without feed-forward or without a lead (then ``compute`` takes the reference
    now only).
    """
    lead = getattr(controller, "feedforward_lead", None)
    if not getattr(controller, "feedforward", False) or lead is None or not np.any(lead > 0.0):
        return None
    return round(float(lead[0]) * 1e9), round(float(lead[1]) * 1e9)


class Prediction:
    """Hold the dead-time predictor and the applied voltages it is fed.

    The dead-time predictor of the laws that take one (configuration.uses_prediction) and the
    history of applied voltages it is fed, carried over from the one before (``old``); and the
    lead of the law's own feed-forward (:func:`feedforward_lead_ns`).
    """

    def __init__(self, controller, settings, old: Prediction | None = None) -> None:
        self.predictor = None
        self.lead_ns = (0, 0)
        self.pushed_ns: int | None = None  # stamp of the last voltage pushed into the predictor
        if old is not None:
            self.pushed_ns = old.pushed_ns
        self.feedforward_lead_ns = feedforward_lead_ns(controller)
        if not uses_prediction(controller, settings):
            return
        self.predictor = DeadTimePredictor(settings.models, 1.0 / settings.rate)
        self.lead_ns = tuple(round(lead * 1e9) for lead in self.predictor.lead)
        if old is not None and old.predictor is not None:
            self.predictor._hist = old.predictor._hist

    def push(self, stamp: int, applied, controller, sent, period_ns: int) -> None:
        """Push the voltage the driver applied at this tick into the predictor's history.

        Push the voltage the driver applied at this tick into the predictor's history (the ticks
        since the last estimate by the stamps: a lost estimate held the voltage before it).
        """
        last, self.pushed_ns = self.pushed_ns, stamp
        ticks = (1 if last is None or stamp <= last
                 else min(round((stamp - last) / period_ns), MAX_PREDICTOR_GAP))
        # the linear model sees the voltage less the friction feed-forward it carries (the law
        # adds that to cancel the friction the model lacks)
        friction = getattr(controller, "friction_voltage", None)
        if friction is not None and sent:
            applied = without_compensation(applied, sent, friction)
        self.predictor.push(applied, ticks)


class StateSchedule:
    """When a tick publishes controller/state: always with a period of 0 (``period_ns``).

    Else one period since the last published stamp, less half the tick spacing (1 kHz and 100 Hz
    give exactly every 10th tick), a mode change, or a stamp older than the last (a restarted
    clock).
    """

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.last_ns: int | None = None  # stamp of the last controller/state published
        self.last_mode = ""

    def due(self, stamp: int, mode: str, rate: float) -> bool:
        """Return whether the tick stamped ``stamp`` [ns] of a ``rate`` [Hz] loop publishes.

        Records the tick when it is due.
        """
        period = self.period_ns
        last = self.last_ns
        if period and last is not None and mode == self.last_mode and stamp >= last:
            spacing = round(1e9 / rate)
            if stamp - last < period - min(spacing, period) // 2:
                return False
        self.last_ns = stamp
        self.last_mode = mode
        return True


def latency_problems(latencies: list[int], margin, controller, figures: dict) -> list[str]:
    """Return the problems of the extra command latencies of a diagnostics period.

    Return the problems of the extra command ``latencies`` [ns] of a diagnostics period (their p99
    against the design's delay ``margin``, or the MPC's period) and put their figures in
    ``figures``.
    """
    problems: list[str] = []
    if not latencies:
        return problems
    p99 = float(np.percentile(latencies, 99)) * 1e-9
    figures["latency_extra_median_ms"] = round(float(np.median(latencies)) * 1e-6, 3)
    figures["latency_extra_p99_ms"] = round(p99 * 1e3, 3)
    if margin is not None:
        figures["delay_margin_ms"] = round(margin.delay_margin * 1e3, 3)
        if p99 >= LATENCY_MARGIN_SHARE * margin.delay_margin:
            problems.append(f"command latency p99 {p99 * 1e3:.1f} ms beyond the designed one tick "
                            f"uses {100 * p99 / margin.delay_margin:.0f} % of the design's delay "
                            f"margin {margin.delay_margin * 1e3:.1f} ms (PM "
                            f"{margin.phase_margin:.1f} deg at {margin.crossover:.0f} rad/s)")
    elif hasattr(controller, "mpc") and p99 >= controller.config.Ts:
        problems.append(f"command latency p99 {p99 * 1e3:.1f} ms beyond the designed one tick "
                        f"exceeds the MPC period {controller.config.Ts * 1e3:.1f} ms")
    return problems


def fallback_problem(controller, last_solves: tuple[int, int]) -> tuple[str, tuple[int, int]]:
    """Return the MPC's fallbacks to its LQ law as a problem, and the new counts.

    Return the MPC's fallbacks to its LQ law since ``last_solves`` (solves, fallbacks) as a problem
    ("" below FALLBACK_SHARE of the solves, or for a controller without fallbacks) and the new
    (solves, fallbacks).
    """
    fallbacks = getattr(controller, "fallbacks", None)
    if fallbacks is None:
        return "", last_solves
    solves = controller.solves
    prev_solves, prev_fallbacks = last_solves
    n, f = solves - prev_solves, fallbacks - prev_fallbacks
    if n > 0 and f > FALLBACK_SHARE * n:
        return (f"MPC fell back to its LQ law on {f} of {n} solves ({controller.last_status})",
                (solves, fallbacks))
    return "", (solves, fallbacks)
