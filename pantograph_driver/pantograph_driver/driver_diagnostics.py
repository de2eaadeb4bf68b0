"""What the servo driver reports on /diagnostics (pure core, no ROS).

The level and message of its status, the loop-health checks of the last second, the backend's
per-tick figures and the sign check's verdict. Levels: 0 OK, 1 WARN, 2 ERROR
(diagnostic_msgs/DiagnosticStatus).

Whether the loop holds its rate (pantograph_common.loop_health): over each second, more than
1 % of the ticks due missed (real time only), or more than 1 % of the commands received late (the
command answering tick k arriving after tick k+1 ran) or rejected while enabled, or any command
watchdog trip, puts /diagnostics at WARN with the figures (e.g. ``missed 27 % of 1000 ticks in the
last 1.0 s (period p99 4.5 ms)``); the driver logs a WARN (at most once per second while it
lasts) and an INFO when it is over.
"""
from __future__ import annotations

from typing import Any

from pantograph_common.loop_health import Event, Share

#: Diagnostic level of each safety state.
STATE_LEVELS = {"ENABLED": 0, "DISABLED": 0, "ESTOPPED": 1, "FAULT": 2}


def driver_summary(status: dict[str, Any], verdict, writer_guard) -> tuple[int, str]:
    """Return (level, message) of the driver's diagnostics.

    From the safety layer's ``status()``, the loop-health ``verdict`` and the command
    ``writer_guard`` (a health warning or a writer conflict is at least WARN).
    """
    level = STATE_LEVELS[status["state"]]
    message = f"{status['state']}: {status['reason']}"
    if verdict.warn:
        level = max(level, 1)
        message += f"; {verdict.message}"
    if writer_guard.active:
        level = max(level, 1)
        message += f"; {writer_guard.reason}"
    return level, message


def health_checks(realtime: bool, ticks: int, missed: int, bad_commands: int, commands: int,
                  watchdog_trips: int, detail: str = "") -> list:
    """Return the loop_health checks of the driver.

    Missed ticks (real time only), late or rejected commands, command watchdog trips (counts since
    the start).
    """
    checks = [Share("missed", "ticks", missed, ticks + missed, detail)] if realtime else []
    return checks + [Share("late or rejected", "commands", bad_commands, commands),
                     Event("command watchdog tripped", watchdog_trips)]


class IoCallRate:
    """The backend's card calls per tick since the last report (``backend.io_calls_per_tick``)."""

    def __init__(self) -> None:
        self.calls = 0
        self.ticks = 0
        self.value = float("nan")

    def values(self, backend_values: dict[str, Any], tick_count: int) -> dict[str, Any]:
        """Return the backend's own figures as ``backend.*``.

        With the calls per tick where it counts them.
        """
        values = {f"backend.{k}": v for k, v in backend_values.items()}
        calls = values.get("backend.io_calls")
        if calls is not None:
            ticks = tick_count - self.ticks
            if ticks > 0:
                self.value = round((int(calls) - self.calls) / ticks, 2)
            self.calls, self.ticks = int(calls), tick_count
            values["backend.io_calls_per_tick"] = self.value
        return values


def sign_check_values(check, refusal: str | None) -> dict[str, Any]:
    """Return the sign check's verdict (``sign_check.*``), empty when none ran."""
    if check is None:
        return {}
    return {"sign_check": "agrees" if refusal is None else refusal,
            "sign_check.implied_voltage_signs": list(check.implied_voltage_signs),
            "sign_check.gain_ratios": [None if j.gain_ratio is None else round(j.gain_ratio, 3)
                                       for j in check.joints]}


__all__ = ["IoCallRate", "STATE_LEVELS", "driver_summary", "health_checks", "sign_check_values"]
