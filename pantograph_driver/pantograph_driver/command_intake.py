"""The servo driver's intake of ``cmd_voltage`` commands (pure core, no ROS).

To the safety layer, or through a model of the transport when one is given (the simulator's timing
faults: an object with ``submit(k, payload)``, which hands the commands to the safety layer when
they are due), and the count of the late or rejected ones. Stamps in ns, voltages in V.
"""
from __future__ import annotations

from typing import Any

from .safety import SafetyLayer, SafetyState


class CommandIntake:
    """Commands of a driver ticking every ``period`` s.

    ``received``, ``bad`` (late: answering a tick older than the last, or rejected while enabled;
    also undecodable ones, counted by the caller), ``last_ns`` (stamp of the last one, -1 before
    any).
    """

    def __init__(self, safety: SafetyLayer, period: float, transport: Any = None) -> None:
        self.safety = safety
        self.period = period
        self.transport = transport
        self.received = 0
        self.bad = 0
        self.last_ns = -1

    def take(self, ns: int, voltage, last_tick_ns: int) -> None:
        """Take the command stamped ``ns`` with ``voltage`` [V, V].

        The last tick was stamped ``last_tick_ns``.
        """
        if self.transport is None:
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        elif ns <= last_tick_ns and ns >= 0:
            # through the modelled transport: the command answering tick k, applied when it says
            self.transport.submit(round(ns * 1e-9 / self.period), (list(voltage), ns * 1e-9))
            accepted = True
        # from the future or negative: the safety layer refuses and counts it as without one
        else:
            accepted = self.safety.submit_command(voltage, ns * 1e-9)
        # late: it answers a tick older than the last (a second copy of the held command, the
        # answer to a repeated tick, is not)
        if ((ns < last_tick_ns and ns != self.last_ns)
                or (not accepted and self.safety.state is SafetyState.ENABLED)):
            self.bad += 1
        self.last_ns = ns


__all__ = ["CommandIntake"]
