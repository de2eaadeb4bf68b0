"""The validation of a motor-voltage command by the safety layer (:mod:`pantograph_driver.safety`).

Pure Python, no ROS import. Units: V, s.

A command needs exactly two finite numbers and a finite stamp; it is rejected -- and counted with
its reason -- if it is NaN/inf, the wrong size or type, stale (stamp older than ``max_command_age``
before the reference time), from the future (newer than the last tick -- a command answers a tick
that happened -- or, with an explicit ``now``, newer than ``max_command_age`` after it), older than
the command already held, or if the layer is not ENABLED. The reference time is the ``now`` the
caller passes, else the time of the last tick, i.e. the stamp of the newest ``joint_states`` the
command can answer (DESIGN §4: ``cmd_voltage`` carries the stamp of the ``joint_states`` it
answers). A rejected command changes nothing; the previously held command stays.
"""
from __future__ import annotations

import math
from typing import Any, Optional, Tuple

import numpy as np

from .safety_config import SafetyState

__all__ = ["CommandRejected", "validate_command"]


class CommandRejected(Exception):
    """A command failed validation: ``args`` = (counter name, message)."""


def validate_command(volts: Any, stamp: Any, now: Optional[float], *, state: SafetyState,
                     inhibited: Optional[str], last_now: Optional[float], max_age: float,
                     held_stamp: Optional[float]) -> Tuple[float, float, float]:
    """(v0, v1, stamp) of a valid command, else :class:`CommandRejected`.

    ``state`` and ``inhibited``: the layer's; ``last_now`` [s]: the time of the last tick (the
    reference when ``now`` is None); ``max_age`` [s]: the stale/future window; ``held_stamp`` [s]:
    the held command's stamp (None without one).
    """
    if isinstance(volts, (str, bytes, bytearray, dict)):
        raise CommandRejected("rejected_invalid",
                              f"command is not a pair of numbers: {type(volts).__name__}")
    if isinstance(volts, np.ndarray):
        if volts.shape != (2,):
            raise CommandRejected("rejected_wrong_size",
                                  f"command has shape {volts.shape}, expected (2,)")
        if volts.dtype.kind not in "biuf":
            raise CommandRejected("rejected_invalid",
                                  f"command has dtype {volts.dtype}, expected real numbers")
    try:
        n = len(volts)
    except TypeError:
        raise CommandRejected("rejected_wrong_size",
                              f"command is not a sequence of 2 voltages: {volts!r}") from None
    if n != 2:
        raise CommandRejected("rejected_wrong_size", f"command has {n} voltages, expected 2")
    try:
        v0 = float(volts[0])
        v1 = float(volts[1])
    except (TypeError, ValueError, IndexError, KeyError):
        raise CommandRejected("rejected_invalid",
                              "command elements are not real numbers") from None
    try:
        s = float(stamp)
    except (TypeError, ValueError):
        raise CommandRejected("rejected_invalid",
                              f"command stamp is not a number: {stamp!r}") from None
    if not (math.isfinite(v0) and math.isfinite(v1)):
        raise CommandRejected("rejected_nonfinite", f"non-finite command voltage ({v0}, {v1})")
    if not math.isfinite(s):
        raise CommandRejected("rejected_nonfinite", f"non-finite command stamp {s}")
    if state is not SafetyState.ENABLED:
        raise CommandRejected("rejected_not_enabled", f"command ignored: driver is {state.name}")
    if inhibited is not None:
        raise CommandRejected("rejected_conflict", f"command refused: {inhibited}")
    ref = float(now) if now is not None else last_now
    age = max_age
    if ref is not None:
        if s < ref - age:
            raise CommandRejected("rejected_stale",
                                  f"stale command: stamp {s:.6f} s is {ref - s:.6f} s old (> "
                                  f"{age} s)")
        # against the last tick a command can only answer a tick that happened (s <= ref); an
        # explicit ``now`` (another clock) allows the same tolerance both ways
        ahead = age if now is not None else 0.0
        if s > ref + ahead:
            raise CommandRejected("rejected_future",
                                  f"command stamp {s:.6f} s is {s - ref:.6f} s after "
                          + ("now" if now is not None else "the newest tick") + f" (> {ahead} s)")
    if held_stamp is not None and s < held_stamp:
        raise CommandRejected(
            "rejected_out_of_order",
            f"command stamp {s:.6f} s is older than the held command's {held_stamp:.6f} s",
        )
    return v0, v1, s
