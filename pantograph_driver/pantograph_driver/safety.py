"""The servo driver's safety layer, identical for every backend (DESIGN §3, §4).

Its configuration is :mod:`pantograph_driver.safety_config`'s.

Every tick the driver hands the newest command to :meth:`SafetyLayer.submit_command`
(when one arrives) and asks :meth:`SafetyLayer.output` for the voltage to write.
Nothing else ever reaches the backend, so these rules hold for the simulator and
for the Quanser card alike:

* **Validation** (``submit_command``, :mod:`pantograph_driver.command_validation`): a command
  needs two finite numbers and a finite stamp, neither stale nor from the future nor older than
  the command held, and an ENABLED layer; a rejected one is counted with its reason and changes
  nothing.
* **Command watchdog**: the newest valid command is held (zero-order hold) for at most
  ``watchdog_periods - 1`` ticks without a new one; at the ``watchdog_periods``-th tick without a
  new command the output is 0 V and ``watchdog_trips`` counts one trip, and the held command is
  forgotten (so a step back of ROS time cannot leave it blocking newer commands as "out of order").
  Not latching: the next valid command resumes control (it is fresh by construction, since stale
  ones are rejected).
* **Clamp** to +/-``voltage_limit`` (<= 10 V, the motors' range, report §4.3),
  counted in ``clamped``.
* **Slew limit**: the output moves by at most ``slew_rate * dt`` per tick from the
  previous output, ``dt`` being the measured time since the previous tick capped
  at the nominal ``period`` (a late tick never allows a bigger jump). Counted in
  ``slew_limited``. Stops (disable, e-stop, fault, watchdog) go to 0 V at once,
  not slewed, and the slew restarts from 0 V.
* **Joint limits and workspace**: each tick the measured angles are checked
  against ``joint_min``/``joint_max`` and the optional ``workspace_guard``
  (the lead wires ``pantograph_kinematics``' workspace check here). Leaving the
  safe set while ENABLED latches an e-stop with the violated constraint as reason.
* **One writer at a time** (:meth:`inhibit`, the driver's
  :mod:`pantograph_driver.command_writers` rule): while inhibited with a reason every command is
  refused (``rejected_conflict``) and the output is 0 V; not a latch (the state stays), lifting it
  lets the next valid command act (the held command is discarded both ways).
* **E-stop / fault latch**: :meth:`estop` (and a limit violation) latch ESTOPPED,
  :meth:`fault` (backend error, non-finite position, a guard that raises) latches
  FAULT; both give 0 V and refuse :meth:`enable` (True) until acknowledged.

States and recovery (what the ``driver/enable`` SetBool service maps to)::

    DISABLED --enable(True)--> ENABLED --enable(False)--> DISABLED
    any --estop()--> ESTOPPED      any --fault()--> FAULT
    ESTOPPED/FAULT --enable(False) or reset()--> DISABLED --enable(True)--> ENABLED

``enable(True)`` is refused while latched, and also while the last measured pose
is outside the safe set. Recovery after a joint-limit / workspace e-stop is
therefore: acknowledge with ``enable(False)``, bring the linkage back inside the
safe set with the motors unpowered (by hand on the bench -- the SRV02 gearbox
back-drives; ``sim/reset`` in the simulator), then ``enable(True)``. No powered
motion outside the safe set is ever allowed: simple, and safe. Commands held
before a stop are discarded; after ``enable(True)`` only commands submitted
afterwards act.

Cost: the per-tick path works on two Python floats instead of numpy arrays
(hand-written on purpose: numpy's per-call overhead dominates on 2-vectors) and
writes into one preallocated array; :meth:`output` returns a read-only view of
it, overwritten at the next call -- copy it to keep it.

The layer is guarded by a lock, so an ``estop()`` from another thread can never
interleave with a tick. Pure Python, no ROS import.
"""

from __future__ import annotations

import math
import threading
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from .command_validation import CommandRejected, validate_command
from .safety_config import (HARD_VOLTAGE_LIMIT, SafetyConfig, SafetyState, WorkspaceGuard,
                            _pose_pair,
                            pose_violations)

__all__ = ["HARD_VOLTAGE_LIMIT", "SafetyState", "SafetyConfig", "SafetyLayer", "WorkspaceGuard"]

_COUNTERS = (
    "accepted", "rejected_nonfinite", "rejected_wrong_size", "rejected_invalid", "rejected_stale",
    "rejected_future", "rejected_out_of_order", "rejected_not_enabled", "rejected_conflict",
    "watchdog_trips",
    "clamped", "slew_limited", "limit_trips", "estops", "faults", "enable_refused", "ticks",
)


def _slew(target: float, previous: float, step: float) -> Tuple[float, bool]:
    """Move from ``previous`` toward ``target`` by at most ``step`` [V]; and whether it limited."""
    d = target - previous
    if d > step:
        return previous + step, True
    if d < -step:
        return previous - step, True
    return target, False


class SafetyLayer:
    """Per-tick safety logic of the servo driver; see the module docstring for the rules.

    Counters (plain ints, also in :meth:`status`): ``accepted``,
    ``rejected_nonfinite``, ``rejected_wrong_size``, ``rejected_invalid``
    (non-numeric), ``rejected_stale``, ``rejected_future``,
    ``rejected_out_of_order``, ``rejected_not_enabled``, ``rejected_conflict``, ``watchdog_trips``,
    ``clamped``, ``slew_limited`` (ticks where the clamp / slew limit acted),
    ``limit_trips``, ``estops``, ``faults``, ``enable_refused``, ``ticks``.
    """

    def __init__(self, config: Optional[SafetyConfig] = None) -> None:
        if config is None:
            config = SafetyConfig()
        if not isinstance(config, SafetyConfig):
            raise ValueError(f"SafetyLayer needs a SafetyConfig, got {config!r}")
        self._cfg = config
        self._lock = threading.Lock()
        self._state = SafetyState.DISABLED
        self._reason = "not enabled yet"
        self._out = np.zeros(2)
        self._view = self._out.view()
        self._view.flags.writeable = False
        self._o0 = 0.0
        self._o1 = 0.0
        self._clear_command()
        self._last_now: Optional[float] = None
        self._pos: Optional[Tuple[float, float]] = None
        self._violations: Tuple[str, ...] = ()
        self._inhibited: Optional[str] = None
        self.last_rejection = ""
        self.last_refusal = ""
        #: called as ``on_event(kind, reason)`` once per safety event, outside the layer's lock:
        #: kind ``ESTOPPED`` / ``FAULT`` (latched), ``enable refused``, ``watchdog`` (the command
        #: watchdog gave 0 V), ``acknowledged`` (a latch cleared by enable(False)). The driver node
        #: logs them (WARN; the acknowledgement INFO), as ros2_control's controllers log theirs.
        self.on_event: Optional[Callable[[str, str], None]] = None
        self._events: list = []
        for name in _COUNTERS:
            setattr(self, name, 0)

    # ------------------------------------------------------------------ #
    @property
    def config(self) -> SafetyConfig:
        return self._cfg

    @property
    def state(self) -> SafetyState:
        return self._state

    @property
    def reason(self) -> str:
        """Why the layer is in its current state (e.g. the violated limit)."""
        return self._reason

    @property
    def last_output(self) -> np.ndarray:
        """Copy of the last output in V."""
        return np.array([self._o0, self._o1])

    @property
    def counters(self) -> Dict[str, int]:
        return {name: getattr(self, name) for name in _COUNTERS}

    # ------------------------------------------------------------------ #
    def reconfigure(self, config: SafetyConfig) -> None:
        """Swap in a new configuration (e.g. after ``ros2 param set``).

        The held output is clamped to the new voltage limit at once; the new
        joint limits apply from the next tick.
        """
        if not isinstance(config, SafetyConfig):
            raise ValueError(f"reconfigure needs a SafetyConfig, got {config!r}")
        with self._lock:
            self._cfg = config
            lim = config.voltage_limit
            self._o0 = min(max(self._o0, -lim), lim)
            self._o1 = min(max(self._o1, -lim), lim)

    # ------------------------------------------------------------------ #
    def submit_command(self, volts: Any, stamp: Any, now: Optional[float] = None) -> bool:
        """Offer a motor-voltage command (V, servo_a/servo_b) stamped ``stamp`` (s).

        ``now`` (s) is the reference for the staleness check; without it the time
        of the last tick is used (the newest ``joint_states`` stamp). Returns True
        if the command is valid and will drive the next ticks; otherwise the
        reason is counted and kept in :attr:`last_rejection`, and nothing else
        changes.
        """
        if now is not None:
            if isinstance(now, bool) or not isinstance(now,
                                                       (int, float, np.integer, np.floating)) \
                    or not math.isfinite(now):
                raise ValueError(f"submit_command: now must be a finite time in s, got {now!r}")
        with self._lock:
            try:
                v0, v1, s = validate_command(volts, stamp, now, state=self._state,
                                             inhibited=self._inhibited,
                                             last_now=self._last_now,
                                             max_age=self._cfg.max_command_age,
                                             held_stamp=(self._cmd_stamp if self._have_cmd
                                                         else None))
            except CommandRejected as rej:
                counter, message = rej.args
                setattr(self, counter, getattr(self, counter) + 1)
                self.last_rejection = message
                return False
            self._c0 = v0
            self._c1 = v1
            self._cmd_stamp = s
            self._have_cmd = True
            self._ticks_since_cmd = 0
            self._wd_expired = False
            self.accepted += 1
            return True

    # ------------------------------------------------------------------ #
    def output(self, now: float, positions: Any) -> np.ndarray:
        """Safe motor voltages (see :meth:`_output`); the events of the tick go to ``on_event``."""
        out = self._output(now, positions)
        if self._events:
            self._emit()
        return out

    def _emit(self) -> None:
        """Hand the queued events to ``on_event``.

        Outside the lock: the listener may call back.
        """
        with self._lock:
            events, self._events = self._events, []
        if self.on_event is not None:
            for kind, reason in events:
                self.on_event(kind, reason)

    def _output(self, now: float, positions: Any) -> np.ndarray:
        """Safe motor voltages (V, shape (2,)) for the tick at time ``now`` (s).

        ``positions`` are the joint angles just read (rad, servo_a/servo_b); they
        are checked against the joint limits and the workspace guard. The result
        is a read-only view of an internal buffer, overwritten by the next call.
        """
        if isinstance(now, bool) or not isinstance(now, (int, float, np.integer, np.floating)):
            raise ValueError(f"output: now must be a finite time in s, got {now!r}")
        now = float(now)
        if not math.isfinite(now):
            raise ValueError(f"output: now must be a finite time in s, got {now!r}")
        p0, p1 = _pose_pair("output", positions)

        with self._lock:
            cfg = self._cfg
            self.ticks += 1
            last_now = self._last_now
            dt = cfg.period
            if last_now is not None:
                measured = now - last_now
                if 0.0 < measured < dt:
                    dt = measured
            self._last_now = now

            if not self._take_pose(cfg, p0, p1):
                return self._zero()
            if self._inhibited is not None:
                return self._zero()

            # Command watchdog: the N-th tick without a new valid command gives 0 V.
            self._ticks_since_cmd += 1
            if self._ticks_since_cmd > cfg.watchdog_periods:
                if not self._wd_expired:
                    self.watchdog_trips += 1
                    self._events.append(("watchdog",
                                         f"no valid command for {cfg.watchdog_periods} ticks: 0 V "
                                                      "until the next one"))
                    # forget the held command: if ROS time stepped back, its stamp would make every
                    # new command "older than the held one" and control would never resume
                    self._clear_command()
                    self._wd_expired = True
                    self._ticks_since_cmd = cfg.watchdog_periods + 1
                return self._zero()
            if not self._have_cmd:
                return self._zero()

            lim = cfg.voltage_limit
            t0 = self._c0
            t1 = self._c1
            if t0 > lim or t0 < -lim or t1 > lim or t1 < -lim:
                t0 = min(max(t0, -lim), lim)
                t1 = min(max(t1, -lim), lim)
                self.clamped += 1
            step = cfg.slew_rate * dt
            t0, limited0 = _slew(t0, self._o0, step)
            t1, limited1 = _slew(t1, self._o1, step)
            if limited0 or limited1:
                self.slew_limited += 1
            self._o0 = t0
            self._o1 = t1
            out = self._out
            out[0] = t0
            out[1] = t1
            return self._view

    def check_pose(self, positions: Any) -> bool:
        """Check a pose read after this tick's voltage was written, without counting a tick.

        For a backend whose single card call writes the voltage :meth:`output` decided on the
        previous pose and reads the new one (``HIL.read_write``): a new pose outside the joint
        limits or the safe workspace while ENABLED latches ESTOPPED, as :meth:`output` would have,
        a non-finite one latches FAULT. Returns False when the voltage just written must be
        replaced by 0 V now (the caller writes it), True otherwise.
        """
        p0, p1 = _pose_pair("check_pose", positions)
        with self._lock:
            was_enabled = self._state is SafetyState.ENABLED
            enabled = self._take_pose(self._cfg, p0, p1)
            if self._pos is None:  # non-finite: FAULT latched
                return False
            return enabled or not was_enabled

    def _take_pose(self, cfg: SafetyConfig, p0: float, p1: float) -> bool:
        """Record the joint angles just read (lock held) and latch what they call for.

        FAULT for a non-finite pose, ESTOPPED for one outside the joint limits or the workspace
        guard while ENABLED (a guard that raises latches FAULT). Returns whether the motors may be
        driven.
        """
        if not (math.isfinite(p0) and math.isfinite(p1)):
            self._pos = None
            if self._state is not SafetyState.FAULT:
                self._latch(SafetyState.FAULT,
                            f"non-finite joint position ({p0}, {p1}) from the backend")
            return False
        self._pos = (p0, p1)
        violations = self._check(cfg, p0, p1)
        self._violations = violations
        if violations and self._state is SafetyState.ENABLED:
            self.limit_trips += 1
            self._latch(SafetyState.ESTOPPED, "left the safe set: " + "; ".join(violations))
        return self._state is SafetyState.ENABLED

    def _check(self, cfg: SafetyConfig, p0: float, p1: float) -> Tuple[str, ...]:
        violations, error = pose_violations(cfg, p0, p1)
        if error is not None and self._state is not SafetyState.FAULT:
            self._latch(SafetyState.FAULT,
                        f"workspace guard raised {type(error).__name__}: {error}")
        return violations

    def _zero(self) -> np.ndarray:
        self._o0 = 0.0
        self._o1 = 0.0
        out = self._out
        out[0] = 0.0
        out[1] = 0.0
        return self._view

    def _clear_command(self) -> None:
        self._have_cmd = False
        self._c0 = 0.0
        self._c1 = 0.0
        self._cmd_stamp = -math.inf
        self._ticks_since_cmd = 0
        self._wd_expired = False

    def _latch(self, state: SafetyState, reason: str) -> None:
        self._state = state
        self._reason = reason
        self._events.append((state.name, reason))
        if state is SafetyState.ESTOPPED:
            self.estops += 1
        elif state is SafetyState.FAULT:
            self.faults += 1
        self._clear_command()
        self._zero()

    # ------------------------------------------------------------------ #
    def enable(self, on: bool) -> bool:
        """See :meth:`_enable`; a refusal and an acknowledgement go to ``on_event``."""
        done = self._enable(on)
        if self._events:
            self._emit()
        return done

    def _enable(self, on: bool) -> bool:
        """``enable(True)``: DISABLED -> ENABLED; ``enable(False)``: any -> DISABLED.

        ``enable(False)`` also acknowledges a latched e-stop or fault. Returns
        whether the requested state was reached; a refusal (latched, or the last
        measured pose outside the safe set) is counted and explained in
        :attr:`last_refusal`.
        """
        with self._lock:
            if not on:
                if self._state in (SafetyState.ESTOPPED, SafetyState.FAULT):
                    self._reason = f"acknowledged {self._state.name}: {self._reason}"
                    self._events.append(("acknowledged", self._reason))
                elif self._state is SafetyState.ENABLED:
                    self._reason = "disabled"
                self._state = SafetyState.DISABLED
                self._clear_command()
                self._zero()
                return True
            if self._state is SafetyState.ENABLED:
                return True
            if self._state in (SafetyState.ESTOPPED, SafetyState.FAULT):
                self.enable_refused += 1
                self.last_refusal = (
                    f"{self._state.name} is latched ({self._reason}); acknowledge with "
                    "enable(False) first"
                )
                self._events.append(("enable refused", self.last_refusal))
                return False
            if self._violations:
                self.enable_refused += 1
                self.last_refusal = (
                    "pose outside the safe set: " + "; ".join(self._violations)
                    + " -- move it back with the motors unpowered, then enable"
                )
                self._events.append(("enable refused", self.last_refusal))
                return False
            self._state = SafetyState.ENABLED
            self._reason = "enabled"
            self._clear_command()
            self._zero()
            return True

    def inhibit(self, reason: Optional[str]) -> None:
        """Refuse every command and output 0 V while ``reason`` (a str) is set; ``None`` lifts it.

        For more than one writer on cmd_voltage (module docstring). The state is unchanged; the
        held command is discarded when the inhibition starts and when it is lifted, so only a
        command submitted afterwards acts.
        """
        if reason is not None and not isinstance(reason, str):
            raise ValueError(f"inhibit: reason must be a str or None, got {reason!r}")
        with self._lock:
            self._inhibited = reason
            self._clear_command()
            if reason is not None:
                self._zero()

    @property
    def inhibited(self) -> Optional[str]:
        """The reason commands are refused (more than one writer), or None."""
        return self._inhibited

    def reset(self) -> None:
        """Acknowledge a latched e-stop/fault: same as ``enable(False)``."""
        self.enable(False)

    def estop(self, reason: str = "e-stop requested") -> None:
        """Latch ESTOPPED (0 V) until acknowledged; a latched FAULT stays FAULT."""
        with self._lock:
            if self._state is SafetyState.FAULT:
                self.estops += 1
                return
            if self._state is SafetyState.ESTOPPED:
                self.estops += 1
                return
            self._latch(SafetyState.ESTOPPED, str(reason))
        self._emit()

    def fault(self, reason: str) -> None:
        """Latch FAULT (0 V), e.g. on a :class:`~pantograph_driver.backend.BackendError`."""
        with self._lock:
            if self._state is SafetyState.FAULT:
                self.faults += 1
                return
            self._latch(SafetyState.FAULT, str(reason))
        self._emit()

    # ------------------------------------------------------------------ #
    def status(self) -> Dict[str, Any]:
        """Diagnostics snapshot: state, reason, limits, counters, last values (plain types)."""
        with self._lock:
            cfg = self._cfg
            data: Dict[str, Any] = {
                "state": self._state.name,
                "reason": self._reason,
                "enabled": self._state is SafetyState.ENABLED,
                "watchdog_expired": self._wd_expired,
                "ticks_since_command": self._ticks_since_cmd,
                "last_output": [self._o0, self._o1],
                "last_command": [self._c0, self._c1] if self._have_cmd else None,
                "last_command_stamp": self._cmd_stamp if self._have_cmd else None,
                "positions": list(self._pos) if self._pos is not None else None,
                "violations": list(self._violations),
                "last_rejection": self.last_rejection,
                "last_refusal": self.last_refusal,
                "inhibited": self._inhibited or "",
                "voltage_limit": cfg.voltage_limit,
                "slew_rate": cfg.slew_rate,
                "watchdog_periods": cfg.watchdog_periods,
                "watchdog_time": cfg.watchdog_time,
                "max_command_age": cfg.max_command_age,
                "joint_min": list(cfg.joint_min),
                "joint_max": list(cfg.joint_max),
                "workspace_guard": cfg.workspace_guard is not None,
            }
            for name in _COUNTERS:
                data[name] = getattr(self, name)
            return data
