"""The servo driver's intake of ``cmd_voltage`` commands (pure core, no ROS).

To the safety layer, or through the timing-fault model when one is set, and the count of the late
or rejected ones. Stamps in ns, voltages in V.
"""
from __future__ import annotations

from .safety import SafetyLayer, SafetyState
from .timing_faults import TimingFaults


class CommandIntake:
    """Commands of a driver ticking every ``period`` s.

    ``received``, ``bad`` (late: answering a tick older than the last, or rejected while enabled;
    also undecodable ones, counted by the caller), ``last_ns`` (stamp of the last one, -1 before
    any).
    """

    def __init__(self, safety: SafetyLayer, period: float,
                 timing_faults: TimingFaults | None = None) -> None:
        self.safety = safety
        self.period = period
        self.timing_faults = timing_faults
        self.received = 0
        self.bad = 0
        self.last_ns = -1

    def take(self, ns: int, voltage, last_tick_ns: int) -> None:
        """Take the command stamped ``ns`` with ``voltage`` [V, V].

        The last tick was stamped ``last_tick_ns``.
        """
        if self.timing_faults is None:
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        elif ns <= last_tick_ns and ns >= 0:
            # through the faulty transport: the command answering tick k, applied when it says
            self.timing_faults.submit(round(ns * 1e-9 / self.period), (list(voltage), ns * 1e-9))
            accepted = True
        # from the future or negative: the safety layer refuses and counts it as without faults
        else:
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        # late: it answers a tick older than the last (a second copy of the held command, the
        # answer to a lockstep repeat, is not)
        if ((ns < last_tick_ns and ns != self.last_ns)
                or (not accepted and self.safety.state is SafetyState.ENABLED)):
            self.bad += 1
        self.last_ns = ns


__all__ = ["CommandIntake"]
