"""The servo driver's real-time clock and per-tick bookkeeping (pure core, no ROS).

The real-time catch-up of a simulated plant, the joint velocity filter, the statistics of the tick
periods, and the refusal of the simulator's own parameters (the driver runs in real time; the
simulator's lockstep clock is :mod:`pantograph_sim.lockstep`). Units: s, rad, rad/s.

In real time a simulated plant advances by the whole periods elapsed on the steady clock since
tick 0 (several plant steps under the held voltage, as real motors keep moving when a tick comes
late; at most ``max_catch_up_periods``, the time beyond is lost), so a late tick does not slow the
simulated plant down against the wall clock the references and stamps follow. Each period beyond
the first is a missed tick.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

#: How many of the latest tick periods the statistics keep.
PERIOD_HISTORY = 5000

#: The simulator's parameters of its lockstep clock, refused by the driver (with ``mode: lockstep``
#: and ``timing_faults.*``).
SIMULATOR_PARAMETERS = ("lockstep_timeout", "lockstep_retries")


class RealtimeCatchUp:
    """Real time: the plant periods a tick advances, from the steady time since tick 0 [s]."""

    def __init__(self, period: float, max_catch_up: int) -> None:
        self.period = period
        self.max_catch_up = max_catch_up
        self.origin = 0.0  # steady time of tick 0 [s]
        self.done = 0  # plant periods advanced since tick 0

    def start(self, wall: float) -> None:
        """Tick 0 runs at steady time ``wall`` [s]."""
        self.origin, self.done = wall, 0

    def due(self, wall: float) -> tuple[int, int, float]:
        """(plant periods to advance at this tick (>= 1), ticks missed, plant time lost [s]).

        The periods beyond the first are missed, those beyond ``max_catch_up`` are lost (not
        simulated).
        """
        due = round((wall - self.origin) / self.period) - self.done
        steps = max(1, due)
        missed, lost_time = 0, 0.0
        if steps > self.max_catch_up:
            lost = steps - self.max_catch_up
            self.origin += lost * self.period
            lost_time = lost * self.period
            steps = self.max_catch_up
            missed += lost
        missed += steps - 1
        self.done += steps
        return steps, missed, lost_time


class TickClock:
    """The wall-clock side of the driver's ticks, in real time.

    The periods between them [s] (``periods``, the latest :data:`PERIOD_HISTORY` kept by
    :func:`period_statistics`), the ticks missed, the plant time lost [s] and the real-time
    catch-up. A clock of another kind (the simulator's lockstep) subclasses it and overrides
    :meth:`begin_tick`.
    """

    def __init__(self, period: float, max_catch_up: int, wall: float) -> None:
        self.catch_up = RealtimeCatchUp(period, max_catch_up)
        self.last_tick = wall  # steady time of the last tick [s]
        self.periods: list[float] = []
        self.missed = 0
        self.time_lost = 0.0  # [s] beyond max_catch_up_periods, never simulated

    def begin_tick(self, wall: float, first: bool) -> int:
        """Start a tick at steady time ``wall`` [s].

        Return the plant periods it advances (>= 1).
        """
        steps = 1
        if not first:
            self.periods.append(wall - self.last_tick)
            steps, missed, lost = self.catch_up.due(wall)
            self.missed += missed
            self.time_lost += lost
        else:
            self.catch_up.start(wall)
        self.last_tick = wall
        return steps


def refuse_simulated_time(overrides: dict[str, Any], backend: str) -> None:
    """Refuse the simulator's own parameters given to the real-time driver (ValueError).

    ``overrides``: the node's parameter overrides, name -> value; ``backend``: its backend's name.
    Simulated time (``mode: lockstep``, ``lockstep_*``) and the timing faults injected in it
    (``timing_faults.*``) are the simulator node's (pantograph_sim).
    """
    if overrides.get("mode") == "lockstep":
        raise ValueError(
            "mode 'lockstep' (simulated time: a tick per answered command, /clock) is the "
            "simulator's: ros2 run pantograph_sim simulator; the servo driver (backend "
            f"{backend!r}) runs in 'realtime'")
    given = sorted(name for name in overrides
                   if name in SIMULATOR_PARAMETERS or name.startswith("timing_faults."))
    if given:
        raise ValueError(
            f"{', '.join(given)}: parameters of the simulator (its mode 'lockstep' and the timing "
            "faults injected in it: ros2 run pantograph_sim simulator); the servo driver (backend "
            f"{backend!r}) runs in real time: unset them")


class VelocityFilter:
    """Joint velocities [rad/s].

    A first-order low-pass (cutoff [rad/s]) of the backward difference of the encoder angles (the
    observers do the real estimation).
    """

    def __init__(self, cutoff: float, period: float) -> None:
        self.alpha = 1.0 - math.exp(-cutoff * period)
        self.period = period
        self.last: tuple[float, float] | None = None
        self.value = [0.0, 0.0]

    def forget_pose(self) -> None:
        """Let the next angles start a new difference.

        The encoders were zeroed or the plant reset.
        """
        self.last = None

    def reset(self) -> None:
        """Velocities to 0 and the pose forgotten."""
        self.last = None
        self.value = [0.0, 0.0]

    def update(self, positions) -> None:
        """Take the angles [rad] of a new tick."""
        p0, p1 = float(positions[0]), float(positions[1])
        last = self.last
        self.last = (p0, p1)
        if last is None:
            return
        alpha, period, (v0, v1) = self.alpha, self.period, self.value
        self.value = [v0 + alpha * ((p0 - last[0]) / period - v0),
                      v1 + alpha * ((p1 - last[1]) / period - v1)]


def period_statistics(periods: list[float]) -> dict[str, float]:
    """Median and 99th percentile [s] of the latest :data:`PERIOD_HISTORY` tick periods.

    Drops the older ones from ``periods`` (in place).
    """
    window = np.asarray(periods[-PERIOD_HISTORY:]) if periods else np.zeros(1)
    del periods[:-PERIOD_HISTORY]
    return {"period_median_s": float(np.median(window)),
            "period_p99_s": float(np.percentile(window, 99))}


def period_p99_detail(periods: list[float], new: int) -> str:
    """``"period p99 X ms"`` over the last ``new`` tick periods, "" when there are none."""
    window = periods[-new:] if new > 0 else []
    return f"period p99 {1e3 * float(np.percentile(window, 99)):.1f} ms" if window else ""


__all__ = ["PERIOD_HISTORY", "RealtimeCatchUp", "SIMULATOR_PARAMETERS", "TickClock",
           "VelocityFilter", "period_p99_detail", "period_statistics", "refuse_simulated_time"]
