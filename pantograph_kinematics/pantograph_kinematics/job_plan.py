"""The plan of a CNC job as :func:`~pantograph_kinematics.planner.plan_job` returns it.

The timed events, the source line per time interval and the :class:`JobPlan` (issue 17 item 2).

Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, s, V.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Tuple

import numpy as np

from .job import Source
from .paths.trajectory import Trajectory


@dataclass(frozen=True)
class TimedEvent:
    """Something that happens at time ``t`` (s) of the plan.

    A tool event, a dwell (``duration`` s at rest from ``t``) or a program stop (the trajectory is
    at rest at ``t``; the executor pauses there). ``item``: the index in :attr:`Job.items`.
    """

    t: float
    item: int
    kind: str  # "tool", "dwell", "stop"
    event: object
    duration: float = 0.0


@dataclass(frozen=True)
class SourceInterval:
    """The job item (``item``, its ``source``) that is drawn from ``t_start`` to ``t_end`` (s)."""

    t_start: float
    t_end: float
    item: int
    source: Source


@dataclass(eq=False)
class JobPlan:
    """A planned job.

    ``trajectory``: what the trajectory generator runs (dwells are held in it); ``events``: tool
    events, dwells and stops at their times; ``intervals``: source line per time interval;
    ``cycle_time`` s (= trajectory.duration); ``lower_bound`` s: no profile within the same
    voltage, friction and feed limits on the same path can be faster (the time along a pointwise
    upper bound of every feasible s': the maximum velocity curve, the feed, and the reach from and
    to every stop under the extreme s'' the voltage allows in each interval). Grid arrays (N,):
    ``s`` m, ``sd`` m/s (s'), ``sdd`` (N-1,) m/s^2 per interval, ``t`` s (motion time: the
    trajectory's time less the dwells before the node). ``voltage_bound`` V: the planned |u| limit;
    ``segments``: the planned lines/arcs.
    """

    trajectory: Trajectory
    events: Tuple[TimedEvent, ...]
    intervals: Tuple[SourceInterval, ...]
    cycle_time: float
    lower_bound: float
    voltage_bound: float
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    t: np.ndarray
    segments: Tuple[object, ...] = field(repr=False, default=())
    corner_deviation: float = 0.0

    def source_at(self, t: float) -> Optional[SourceInterval]:
        """Return the interval drawn at time t (s), None outside any motion."""
        starts = [iv.t_start for iv in self.intervals]
        k = int(np.searchsorted(starts, t, side="right")) - 1
        if 0 <= k < len(self.intervals) and t <= self.intervals[k].t_end:
            return self.intervals[k]
        return None



__all__ = ["JobPlan", "SourceInterval", "TimedEvent"]
