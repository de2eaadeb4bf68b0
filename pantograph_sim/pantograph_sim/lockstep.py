"""The simulator's lockstep clock (pure core, no ROS).

In lockstep the next tick runs as soon as the command answering the current tick arrives, and the
time is simulated: tick k is stamped k periods (published on ``/clock`` by the simulator node).
After ``lockstep_timeout`` wall seconds without an answer the same tick is published again (the
observer and the controller answer a repeated stamp with their last output, unchanged), and after
``lockstep_retries`` repeats the tick advances anyway, so a dead controller never stalls the
simulation (the command watchdog then brings the motors to 0 V). Held (between two experiments of
the main job), the loop neither ticks nor repeats. Units: s (wall time on the steady clock).
"""
from __future__ import annotations

from pantograph_driver.loop_timing import TickClock


class LockstepPacer:
    """Lockstep: whether an unanswered tick is published again or advanced without its command."""

    def __init__(self, timeout: float, retries: int) -> None:
        self.timeout = timeout
        self.retries = retries
        self.repeats = 0
        self.held = False

    def ticked(self) -> None:
        """Note that a tick ran: no repeat of it yet."""
        self.repeats = 0

    def watch(self, idle: float) -> str | None:
        """After ``idle`` wall seconds without a tick.

        ``"repeat"`` (publish the same tick again), ``"advance"`` (tick without the command) or
        None (wait; also while held).
        """
        if self.held or idle < self.timeout:
            return None
        self.repeats += 1
        return "repeat" if self.repeats <= self.retries else "advance"


class LockstepClock(TickClock):
    """The wall-clock side of the lockstep ticks.

    The periods between them [s], the ticks advanced without their command (``missed``) and the
    pacing (:class:`LockstepPacer`); a tick advances the plant one period.
    """

    def __init__(self, period: float, max_catch_up: int, timeout: float, retries: int,
                 wall: float) -> None:
        super().__init__(period, max_catch_up, wall)
        self.pacer = LockstepPacer(timeout, retries)

    @property
    def held(self) -> bool:
        """Whether the loop is held between two ticks."""
        return self.pacer.held

    def begin_tick(self, wall: float, first: bool) -> int:
        """Start a tick at steady time ``wall`` [s]; it advances one plant period."""
        if not first:
            self.periods.append(wall - self.last_tick)
        self.last_tick = wall
        self.pacer.ticked()
        return 1

    def hold(self, held: bool, wall: float) -> None:
        """Hold the loop between two ticks (or release it), at steady time ``wall`` [s]."""
        self.pacer.held = bool(held)
        self.last_tick = wall

    def watch(self, wall: float) -> str | None:
        """At steady time ``wall`` [s], with no answer since the last tick.

        ``"repeat"`` the last tick, ``"advance"`` without its command (a missed tick), or None
        (:class:`LockstepPacer`).
        """
        action = self.pacer.watch(wall - self.last_tick)
        if action == "repeat":
            self.last_tick = wall
        elif action == "advance":
            self.missed += 1
        return action


def simulated_time(tick: int, period: float) -> tuple[float, int]:
    """Return the simulated time of tick ``tick`` of ``period`` s: (s, ns), k periods."""
    ns = round(tick * period * 1e9)
    return ns * 1e-9, ns


__all__ = ["LockstepClock", "LockstepPacer", "simulated_time"]
