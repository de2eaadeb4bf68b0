"""One CNC job's run on the trajectory generator (no ROS; the ``execute_job`` action wires it).

A :class:`JobRun` holds the pure :class:`~pantograph_kinematics.job_execution.JobExecution` of a
goal, the phase the generator streams (the approach, the plan between program stops, a stop along
the path, a resume), what the callbacks collect for it (end-effector samples for the contour
error, controller/state saturation) and the run's state: ``approach``, ``running``, ``settling``
(in-position wait before the tool goes down), ``stopping`` (a cancel), ``pausing``, ``paused``.
:meth:`JobRun.advance`, called every ``job.feedback_period`` of node time, says what comes next;
:meth:`JobRun.outcome` and :meth:`JobRun.feedback` give the action's result and feedback fields.

After the approach, and at a planned rest before the tool goes down, the job waits until the end
effector is in position (within ``tolerance`` m of the point, as a CNC waits after a rapid) or
``timeout`` s have passed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .job_execution import JobExecution, Phase
from .paths import Trajectory


def in_position(here, point, waited: float, tolerance: float, timeout: float) -> bool:
    """Whether ``here`` (m, or None: not measured) is within ``tolerance`` (m) of ``point``.

    Or ``waited`` (s) has reached ``timeout`` (s).
    """
    near = here is not None and math.hypot(here[0] - point[0], here[1] - point[1]) <= tolerance
    return near or waited >= timeout


@dataclass
class Step:
    """What :meth:`JobRun.advance` says comes next.

    ``start`` (run ``phase``), ``done`` (success), ``canceled`` (the stop of a cancel came to
    rest), or ``feedback`` (go on; ``log``: a line to log). ``events``: tool events to publish
    first; ``end``: node time the run ended [s].
    """

    kind: str
    phase: Optional[Phase] = None
    message: str = ""
    end: float = 0.0
    events: list = field(default_factory=list)
    log: str = ""


class JobRun:
    """One execute_job goal's run; see the module docstring."""

    def __init__(self, execution: JobExecution) -> None:
        self.execution = execution
        self.phase: Optional[Phase] = None
        self.trajectory: Optional[Trajectory] = None
        self.t0 = 0.0
        self.samples: list = []  # (x, y, plan time)
        self.saturation: list = []  # (stamp, saturated)
        self.state = "approach"
        self.cancelling = False
        self.job_start: Optional[float] = None  # node time the job's first motion started [s]
        self.paused_at: Optional[float] = None
        self.paused_total = 0.0
        self.settle_since = 0.0  # node time an in-position wait began [s]
        self.stop_tau = 0.0  # plan time where the last stop came to rest [s]

    # ------------------------------------------------------------ what the callbacks give
    def add_sample(self, trajectory: Trajectory, t: float, x: float, y: float) -> None:
        """Return an end-effector sample (m) at time ``t`` (s) of the streamed ``trajectory``.

        Kept while it is this job's drawn phase (not after a run's end, at a planned rest: the
        in-position wait, whose plan time is already the next drawn motion's).
        """
        phase = self.phase
        if (trajectory is self.trajectory and phase is not None and phase.is_job
                and not (t > trajectory.duration and phase.kind != "stop")):
            self.samples.append((x, y, phase.tau(t)))

    def wants_saturation(self) -> bool:
        return self.phase is not None and self.phase.is_job and self.state != "paused"

    def due_events(self, t: float) -> list:
        """Return the tool events due at phase time ``t`` (s) of a drawn phase."""
        phase = self.phase
        return (
            self.execution.due_events(phase.tau(t)) if phase is not None and phase.is_job else []
        )

    def drain(self) -> None:
        """Hand what the callbacks collected to the execution."""
        samples, self.samples = self.samples, []
        if samples:
            arr = np.array(samples)
            self.execution.add_samples(arr[:, :2], arr[:, 2])
        saturation, self.saturation = self.saturation, []
        for stamp, saturated in saturation:
            self.execution.add_saturation(stamp, saturated)

    # ------------------------------------------------------------ phases
    def began(self, phase: Phase, t0: float) -> None:
        """``phase`` started streaming at node time ``t0`` (s)."""
        self.phase, self.trajectory, self.t0 = phase, phase.trajectory, t0
        if phase.is_job and self.job_start is None:
            self.job_start = t0
        if self.paused_at is not None:
            self.paused_total += t0 - self.paused_at
            self.paused_at = None

    def stop(self, now: float, state: str) -> Phase:
        """Return the deceleration along the path from where the phase is at ``now`` (s)."""
        self.state = state
        return self.execution.stop(self.phase, now - self.t0)

    def resume(self) -> Phase:
        """Return the phase that goes on from the last rest."""
        self.state = "running"
        return self.execution.resume(self.stop_tau)

    def advance(self, now: float, here, tolerance: float, timeout: float) -> Step:
        """Return what comes next at node time ``now`` (s).

        The end effector at ``here`` (m or None).
        """
        phase = self.phase
        t = now - self.t0
        self.drain()
        tau = phase.tau(t)
        ended = t >= phase.trajectory.duration and self.state not in ("paused", "settling")
        execution = self.execution
        if self.state == "settling" and in_position(here, execution.rest_point(self.stop_tau),
                                                    now - self.settle_since, tolerance, timeout):
            return Step("start", self.resume())
        if not ended:
            return Step("feedback")
        end = self.t0 + phase.trajectory.duration
        if self.cancelling:
            return Step("canceled", message="cancelled: decelerated along the path and stopped "
                        f"on it at {execution.progress(tau):.1%}", end=end)
        log = ""
        if phase.kind == "stop":  # a pause came to rest
            self.stop_tau, self.state, self.paused_at = tau, "paused", end
            if tau >= execution.plan.cycle_time:
                self.state = "running"
        elif phase.is_job or in_position(here, execution.job.start, now - end, tolerance, timeout):
            # (after the approach: once the end effector is in position at the job's start)
            nxt, why = execution.next_phase(phase)
            if nxt is not None:
                self.state = "running"
                return Step("start", nxt)
            if why == "done":
                return Step(
                    "done",
                    message=f"job done in {end - self.job_start - self.paused_total:.3f} s",
                    end=end, events=list(execution.due_events(math.inf)),
                )
            self.stop_tau = tau
            if why == "settle":  # the tool goes down once the end effector is in position
                self.state, self.settle_since = "settling", end  # (a part of the cycle time)
            else:
                self.state, self.paused_at = "paused", end  # a program stop (M0/M1)
                log = (f"program stop at {execution.source(tau)}: paused; "
                       "resume with execute_job/pause false")
        # a pause that came to rest at the job's end
        if phase.kind == "stop" and self.state != "paused":
            return Step("done", message="job done", end=end)
        return Step("feedback", log=log)

    # ------------------------------------------------------------ the action's fields
    def feedback(self, now: float) -> dict:
        """Return the feedback fields at node time ``now`` (s)."""
        phase = self.phase
        t = now - self.t0
        tau = phase.tau(t)
        source = self.execution.source(tau) if phase.is_job else None
        return {"line": int(source.line or 0) if source is not None else 0,
                "n": int(source.n) if source is not None and source.n is not None else -1,
                "element": (source.element or "") if source is not None else "",
                "phase": self.state,
                "progress": self.execution.progress(tau) if phase.is_job else 0.0,
                "contour_error": self.execution.last_error if phase.is_job else math.nan,
                "reference": phase.trajectory.position_xy(t)}

    def outcome(self, end: float) -> dict:
        """Return the result's figures for a run that ended at node time ``end`` (s).

        Cycle time, plan, contour error, saturation, corner deviation, placement (``offset`` as (x,
        y) m).
        """
        self.drain()
        ex = self.execution
        cycle = (end - self.job_start - self.paused_total) if self.job_start is not None else 0.0
        fig = ex.figures(cycle)
        placed = ex.prepared
        return {
            "cycle_time": fig.cycle_time, "lower_bound": ex.plan.lower_bound,
            "planned_cycle_time": ex.plan.cycle_time, "contour_error_rms": fig.contour_error_rms,
            "contour_error_p95": fig.contour_error_p95, "contour_error_max": fig.contour_error_max,
            "samples": fig.samples, "saturation_time": fig.saturation_time,
            "corner_deviation": fig.corner_deviation,
            "planned_corner_deviation": ex.plan.corner_deviation, "scale": placed.scale,
            "rotation": placed.rotation, "offset": tuple(placed.translation),
        }
