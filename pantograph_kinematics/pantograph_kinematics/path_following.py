"""The reference stream of the trajectory generator (no ROS).

Which path runs, where the reference is at each tick, and when the stream stops (report 5.5, 6.7;
the node ``trajectory_generator`` wires it to its timer and topics).

Each sample is the exact time law at that instant in Python floats (``Trajectory.position_xy``).
Paths start where the reference is (or, before any, at the measured end effector), so the
reference never jumps; before the first ``end_effector`` a path is refused.

The stream says something only while it has something to say: after a path's end, a stop, or an
interruption it gives the point where the reference came to rest for ``hold_time`` (0.05 s: the
ik's feed-forward comes to rest with it) and then nothing, so that a reference published by hand
is followed until the next path starts.

Timing: a path's time origin t0 leads the publishing of its ``path`` message by ``PUBLISH_LEAD``
plus the learnt cost of stamping its poses (:meth:`PathFollower.origin`), so the poses' stamps and
the reference stream agree and the first reference is the start point; if the first tick comes
after t0 anyway (a loaded machine, a lagging /clock), or the first tick after t0 comes more than
``START_TOLERANCE`` after it (the process stalled after a tick before t0), t0 moves to that tick
(``Tick.late``: the path is stamped and published again). A splice (a CNC job's stop) continues the
moving reference at its own t0, with no lead and no late start.

Interruptions, each with the reason in ``PathFollower.interrupted`` for the action that runs the
path:

- ROS time going back (a restarted simulator: a new plant, its time from 0): the path's timeline is
  gone; the reference holds where it was (``Tick.jumped``) instead of jumping to the path's start.
- No ``joint_states`` for ``measurement_timeout`` seconds while a path runs (the driver, or the
  network to it, is down; the driver has long applied 0 V by its watchdog): the reference holds
  where the end effector was last measured (``Tick.lost``); when measurements come back (the first
  ``end_effector`` after the loss) the reference is set to where the end effector is then.

The tracking error is taken on each ``end_effector`` message, against the path at that message's
stamp, so it does not depend on the rates of either stream (at the node's clock instead when the
stamp is more than ``STAMP_WINDOW`` away from it: another time base).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .paths import Trajectory, hold
from .workspace import Workspace

#: Fixed part of the lead of a path's t0 over its publishing [s].
PUBLISH_LEAD = 0.005
#: The first tick after a path's t0 may come this late after it [s] (two periods of the
#: generator's 200 Hz) when a tick came before t0; later, the process stalled in between (seen in
#: real time: 116 ms, a 13 mrad step of the reference from rest answered with +/-10 V) and t0 moves
#: to that tick, as for a late first tick.
START_TOLERANCE = 0.01
#: Initial estimate of the time to stamp and publish one pose of ``path`` [s].
POSE_COST = 12e-6
#: end_effector stamps further than this from the node's clock [s] are another time base (say a
#: lockstep simulator while the node is not on use_sim_time): the error is taken at "now" instead.
STAMP_WINDOW = 1.0


class ErrorStats:
    """Running RMS, maximum and last tracking error [m] (constant memory at any rate)."""

    def __init__(self) -> None:
        self.count = 0
        self.sum_squares = 0.0
        self.max = math.nan
        self.last = math.nan

    def add(self, error: float) -> None:
        self.count += 1
        self.sum_squares += error * error
        self.max = error if self.count == 1 else max(self.max, error)
        self.last = error

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_squares / self.count) if self.count else math.nan


@dataclass
class Tick:
    """What one tick of the stream publishes.

    The reference ``xy`` (m) at path time ``t`` (s) of ``trajectory``; the path is to be stamped
    and published again when it started ``late`` (s) after its t0; ``lost`` (s without
    joint_states) or ``jumped`` (s ROS time went back) when the path was just interrupted.
    """

    xy: tuple
    t: float
    trajectory: Trajectory
    late: float = 0.0
    lost: float = 0.0
    jumped: float = 0.0


class PathFollower:
    """The path the stream follows and its state; see the module docstring.

    The caller serialises the calls (the node holds its lock around them).
    """

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        self.trajectory: Optional[Trajectory] = None
        self.t0 = 0.0
        self.measured: Optional[np.ndarray] = None  # (x, y) m of the last end_effector
        self.last_reference: Optional[tuple] = None  # (x, y) m of the last reference
        self.errors = ErrorStats()
        self.pose_cost = POSE_COST
        self.finished = threading.Event()  # set: idle, held, or past the path's end
        self.quiet = True  # idle: nothing is published until the next path
        self.interrupted: Optional[tuple] = None  # (the trajectory an interruption stopped, why)
        self.joint_states = 0  # joint_states received
        # until the path's first tick after its t0 (or its first tick)
        self._first_reference = False
        self._ticked_before_start = False  # a tick of the path came before its t0
        self._splice = False  # the running path continues a moving reference (no late start)
        # measurements lost: hold where the end effector is when they are back
        self._rehold = False
        self._hold_unpublished = False  # a hold set between ticks: published at least once
        self._joint_states_seen = -1  # the count at the last tick
        self._measured_at = -math.inf  # time the count last changed [s]
        self._last_published = -math.inf  # time of the last reference [s]
        self._quiet_from = math.inf  # time from which nothing is published [s]

    @property
    def active(self) -> bool:
        """Whether the stream publishes (a path or a hold runs)."""
        return self.trajectory is not None and not self.quiet

    def start_point(self, now: float) -> np.ndarray:
        """Where a new path starts: the running path's reference at ``now`` (s).

        When idle, the measured end effector (else the last reference). ValueError before any of
        them.
        """
        if self.trajectory is not None and not self.finished.is_set():
            return self.trajectory.position(now - self.t0)
        for point in (self.measured, self.last_reference):
            if point is not None:
                return np.array(point, dtype=float)
        # starting anywhere else (say the workspace's centre) would be a jump of the reference
        raise ValueError("no end_effector received yet, so where the path would start is unknown "
                         "(is the ik node running and discovered?); try again in a moment")

    def clear(self) -> None:
        """Forget the path and the last reference (idle; nothing is published)."""
        self.trajectory = None
        self.last_reference = None
        self.finished.set()
        self.quiet = True

    def origin(self, now: float, poses: int) -> float:
        """Return the t0 (s) of a path of ``poses`` poses requested at ``now``.

        Ahead of its publishing.
        """
        return now + PUBLISH_LEAD + self.pose_cost * poses

    def learn_pose_cost(self, poses: int, seconds: float) -> None:
        """Learn the cost of stamping and publishing a pose from a path's (with a margin)."""
        if poses > 100 and seconds > 0.0:
            self.pose_cost = max(POSE_COST, 1.5 * seconds / poses)

    def begin(
        self, trajectory: Trajectory, t0: float, hold_time: float, splice: bool = False
    ) -> None:
        """Follow ``trajectory`` (validated) from ``t0`` (s) on."""
        self._splice = splice
        self._rehold = False
        self.trajectory = trajectory
        self.t0 = t0
        self._first_reference = True
        self._ticked_before_start = False
        self.errors = ErrorStats()
        self.finished.clear()
        self.quiet = False
        self._quiet_from = t0 + trajectory.duration + hold_time

    def hold(self, point, now: float, hold_time: float) -> Trajectory:
        """Replace the path by a hold at ``point`` (m) from ``now`` (s), given for ``hold_time``.

        At the last reference instead when ``point`` (a measured one) is outside the safe
        workspace.
        """
        try:
            self.trajectory = hold(np.asarray(point, float), workspace=self.workspace)
        # the plant left the safe set (the driver's e-stop): the reference stays
        except ValueError:
            if self.last_reference is None:
                raise
            self.trajectory = hold(
                np.asarray(self.last_reference, float), workspace=self.workspace
            )
        self.t0 = now
        self.quiet = False
        self._quiet_from = now + hold_time
        self._first_reference = False
        self._hold_unpublished = True
        self._path = None
        self.finished.set()
        return self.trajectory

    def stop(self, now: float, hold_time: float) -> Optional[np.ndarray]:
        """Hold the reference where it is at ``now``; that point (m), or None with no path."""
        if self.trajectory is None:
            return None
        here = self.trajectory.position(now - self.t0)
        self.hold(here, now, hold_time)
        return here

    def on_end_effector(self, x: float, y: float, stamp: float, now: float, hold_time: float):
        """Return a measured end effector (m) stamped ``stamp`` at ``now`` (s): (held, t).

        ``held`` the point (m) the reference now holds when it ended a measurement loss (else
        None); ``t`` the path time at which its tracking error was taken (None when none was).
        """
        self.measured = np.array([x, y])
        if self._rehold:
            self._rehold = False
            return self.hold(self.measured, now, hold_time).position_xy(0.0), None
        trajectory = self.trajectory
        # idle, or t0 not final before the first tick
        if trajectory is None or self._first_reference:
            return None, None
        t = (stamp if abs(stamp - now) <= STAMP_WINDOW else now) - self.t0
        if t >= 0.0:
            rx, ry = trajectory.position_xy(t)
            self.errors.add(math.hypot(rx - x, ry - y))
        return None, t

    def _measurement_lost(self, now: float, timeout: float) -> float:
        """Seconds without joint_states if more than ``timeout`` (0: never) while a path runs.

        Else 0.
        """
        if self.joint_states != self._joint_states_seen:
            self._joint_states_seen = self.joint_states
            self._measured_at = now
            return 0.0
        quiet = now - max(self._measured_at, self.t0)  # a path's start gives it the timeout again
        return quiet if 0.0 < timeout < quiet and not self.finished.is_set() else 0.0

    def tick(self, now: float, timeout: float, hold_time: float) -> Optional[Tick]:
        """Return the reference to publish at ``now`` (s), or None (idle, or the hold ended)."""
        trajectory = self.trajectory
        if trajectory is None or self.quiet:
            return None
        lost = self._measurement_lost(now, timeout)
        jumped = 0.0
        if lost and self.last_reference is not None:
            point = self.measured if self.measured is not None else self.last_reference
            interrupted, trajectory = trajectory, self.hold(point, now, hold_time)
            held = trajectory.position_xy(0.0)
            where = (
                "where the end effector was last measured"
                if np.allclose(held, point, rtol=0.0, atol=1e-12)
                else "the last reference (the end effector was last measured outside the safe "
                     "workspace)"
            )
            self.interrupted = (interrupted, f"aborted: no joint_states for {lost:.2f} s (the "
                                             "driver or the network to it is down); holding "
                                             f"{where} ({held[0]:.4f}, {held[1]:.4f}) m")
            self._rehold = True
        elif now < self._last_published - 1e-3 and self.last_reference is not None:
            # a path sampled at now - t0 would put the reference at its start: hold the last one
            jumped = self._last_published - now
            self.interrupted = (trajectory, f"aborted: ROS time jumped back by {jumped:.3f} s "
                                            "(a restarted simulator?); holding the last reference")
            trajectory = self.hold(self.last_reference, now, hold_time)
        elif now > self._quiet_from and not self._first_reference and not self._hold_unpublished:
            # at rest for hold_time: the controller holds it; nothing until the next path (a hold
            # whose time passed before a tick came, the process starved, still goes out once)
            self.quiet = True
            self.finished.set()
            return None
        else:
            lost = 0.0
        self._hold_unpublished = False
        self._last_published = now
        t = now - self.t0
        late = 0.0
        if self._first_reference and t < 0.0 and not self._splice:
            # before t0: the start point; wait for the first tick after it
            self._ticked_before_start = True
        # the path's first tick at or after t0 (a splice: its first tick)
        elif self._first_reference:
            self._first_reference = False
            if not self._splice and t > (START_TOLERANCE if self._ticked_before_start else 0.0):
                # the lead was too short, the /clock lagged, or the process stalled between a tick
                # before t0 and the first after it: start now instead of jumping into the path
                late, t = t, 0.0
                self.t0 += late
                self._quiet_from += late
        xy = trajectory.position_xy(t)
        if t > trajectory.duration:
            self.finished.set()
        self.last_reference = xy
        return Tick(xy, t, trajectory, late, lost, jumped)
