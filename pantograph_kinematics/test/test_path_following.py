"""The trajectory generator's reference stream (path_following, no ROS).

The start point, the late start, the hold after a path's end and a stop, the interruptions (ROS
time going back, no joint_states) and the tracking error at the measurements' stamps.
"""
import math

import numpy as np
import pytest

from pantograph_kinematics.path_following import (
    PUBLISH_LEAD, STAMP_WINDOW, ErrorStats, PathFollower,
)
from pantograph_kinematics.paths import PathLimits, point_to_point
from pantograph_kinematics.workspace import Workspace

HOLD = 0.05
A, B = (0.15, 0.16), (0.16, 0.16)


def follower_on_a_line(t0=10.0):
    f = PathFollower(Workspace())
    f.on_end_effector(*A, stamp=t0 - 1.0, now=t0 - 1.0, hold_time=HOLD)
    trajectory = point_to_point(f.start_point(t0 - 1.0), B, PathLimits(0.01, 0.1))  # 1.1 s
    f.begin(trajectory, t0, HOLD)
    return f, trajectory


def test_a_path_starts_at_the_measured_end_effector_and_none_before_it():
    f = PathFollower(Workspace())
    with pytest.raises(ValueError, match="no end_effector received yet"):
        f.start_point(0.0)
    assert f.tick(0.0, 0.5, HOLD) is None  # idle: nothing
    f.on_end_effector(*A, stamp=0.0, now=0.0, hold_time=HOLD)
    np.testing.assert_array_equal(f.start_point(0.0), A)
    assert f.origin(1.0, 1000) == pytest.approx(1.0 + PUBLISH_LEAD + 1000 * f.pose_cost)


def test_the_stream_follows_the_path_then_holds_its_end_for_hold_time_then_says_nothing():
    f, trajectory = follower_on_a_line()
    first = f.tick(10.0 - 1e-3, 0.0, HOLD)  # before t0: the start point, on time (no late start)
    assert first.late == 0.0 and first.xy == pytest.approx(A)
    started = f.tick(10.0 + 4e-3, 0.0, HOLD)  # the first tick after t0, within START_TOLERANCE
    assert started.late == 0.0 and started.t == pytest.approx(4e-3)
    mid = f.tick(10.0 + trajectory.duration / 2, 0.0, HOLD)
    assert mid.late == 0.0 and mid.xy == pytest.approx(
        trajectory.position_xy(trajectory.duration / 2)
    )
    end = 10.0 + trajectory.duration
    assert f.tick(end + HOLD / 2, 0.0, HOLD).xy == pytest.approx(B) and f.finished.is_set()
    assert f.tick(end + 2 * HOLD, 0.0, HOLD) is None and f.quiet and not f.active
    np.testing.assert_allclose(f.start_point(end + 3 * HOLD), A)  # idle: the measured end effector


def test_a_late_first_tick_moves_t0_but_a_splice_keeps_its_t0():
    f, _ = follower_on_a_line()
    tick = f.tick(10.02, 0.0, HOLD)
    assert tick.late == pytest.approx(0.02) and tick.t == 0.0 and f.t0 == pytest.approx(10.02)
    assert tick.xy == pytest.approx(A)
    f, trajectory = follower_on_a_line()
    f.begin(trajectory, 10.0, HOLD, splice=True)
    tick = f.tick(10.02, 0.0, HOLD)
    assert tick.late == 0.0 and tick.t == pytest.approx(0.02) and f.t0 == 10.0


def test_a_stall_between_a_tick_before_t0_and_the_first_after_it_moves_t0_to_that_tick():
    """Real time: a tick before t0 (the lead), then the process stalls.

    The first tick after t0 comes 116 ms after it. Without the move the reference would jump 116 ms
    into the path from rest.
    """
    f, trajectory = follower_on_a_line()
    assert f.tick(10.0 - 1e-3, 0.0, HOLD).late == 0.0
    tick = f.tick(10.116, 0.0, HOLD)
    assert tick.late == pytest.approx(0.116) and tick.t == 0.0 and f.t0 == pytest.approx(10.116)
    assert tick.xy == pytest.approx(A)
    # and only once: later ticks follow the moved timeline, however sparse
    later = f.tick(10.116 + trajectory.duration / 2, 0.0, HOLD)
    assert later.late == 0.0 and later.xy == pytest.approx(
        trajectory.position_xy(trajectory.duration / 2)
    )


def test_a_stop_holds_where_the_reference_is():
    f, trajectory = follower_on_a_line()
    f.tick(10.0, 0.0, HOLD)
    here = f.stop(10.0 + trajectory.duration / 3, HOLD)
    np.testing.assert_allclose(here, trajectory.position(trajectory.duration / 3))
    assert f.tick(10.0 + trajectory.duration / 3 + 0.01, 0.0, HOLD).xy == pytest.approx(
        tuple(here)
    )
    assert PathFollower(Workspace()).stop(0.0, HOLD) is None


def test_time_going_back_holds_the_last_reference_instead_of_jumping_to_the_start():
    f, trajectory = follower_on_a_line()
    f.tick(10.0, 0.0, HOLD)
    last = f.tick(10.0 + trajectory.duration / 2, 0.0, HOLD).xy
    tick = f.tick(0.5, 0.0, HOLD)  # a restarted simulator's clock
    assert tick.jumped == pytest.approx(
        9.5 + trajectory.duration / 2
    ) and tick.xy == pytest.approx(last)
    assert f.interrupted[0] is trajectory and "jumped back" in f.interrupted[1]


def test_no_joint_states_holds_where_the_end_effector_was_then_where_it_is_when_back():
    f, trajectory = follower_on_a_line()
    f.joint_states = 1
    f.tick(10.0, 0.5, HOLD)
    f.on_end_effector(0.151, 0.16, stamp=10.1, now=10.1, hold_time=HOLD)
    assert f.tick(10.3, 0.5, HOLD).lost == 0.0  # within the timeout
    tick = f.tick(10.6, 0.5, HOLD)
    assert tick.lost == pytest.approx(0.6) and tick.xy == pytest.approx((0.151, 0.16))
    assert f.interrupted[0] is trajectory and "no joint_states" in f.interrupted[1]
    held, t = f.on_end_effector(0.152, 0.16, stamp=10.7, now=10.7, hold_time=HOLD)
    assert (
        held == pytest.approx((0.152, 0.16))
        and t is None
        and f.tick(10.71, 0.5, HOLD).xy == pytest.approx(held)
    )
    assert PathFollower(Workspace())._measurement_lost(100.0, 0.0) == 0.0  # timeout 0: never


def test_the_tracking_error_is_taken_at_the_measurements_stamp_or_now_for_another_time_base():
    f, trajectory = follower_on_a_line()
    # t0 not final yet
    assert f.on_end_effector(*A, stamp=10.0, now=10.0, hold_time=HOLD) == (None, None)
    f.tick(10.0, 0.0, HOLD)
    t = trajectory.duration / 2
    x, y = trajectory.position_xy(t)
    assert f.on_end_effector(x, y + 1e-3, stamp=10.0 + t, now=10.0 + t + 0.01, hold_time=HOLD) == (
        None,
        pytest.approx(t),
    )
    assert f.errors.last == pytest.approx(1e-3, rel=1e-9)
    _, t_now = f.on_end_effector(
        x, y, stamp=10.0 + t + 2 * STAMP_WINDOW, now=10.0 + t, hold_time=HOLD
    )
    assert t_now == pytest.approx(t) and f.errors.count == 2


def test_error_stats_are_the_rms_max_and_last():
    stats = ErrorStats()
    assert math.isnan(stats.rms) and math.isnan(stats.max)
    for e in (3.0, 4.0, 1.0):
        stats.add(e)
    assert (
        stats.rms == pytest.approx(math.sqrt(26.0 / 3.0))
        and stats.max == 4.0
        and stats.last == 1.0
    )


def test_a_measured_point_outside_the_safe_workspace_is_not_held_the_last_reference_stays():
    f, trajectory = follower_on_a_line()
    f.joint_states = 1
    f.tick(10.0, 0.5, HOLD)
    last = f.tick(10.1, 0.5, HOLD).xy
    outside = (0.191761, 0.0595183)  # alpha 14 deg < 20 deg (a plant the driver e-stopped)
    f.on_end_effector(*outside, stamp=10.1, now=10.1, hold_time=HOLD)
    tick = f.tick(10.7, 0.5, HOLD)
    assert (
        tick.lost
        and tick.xy == pytest.approx(last)
        and "outside the safe workspace" in f.interrupted[1]
    )
    # measurements back
    held, _ = f.on_end_effector(*outside, stamp=10.8, now=10.8, hold_time=HOLD)
    assert held == pytest.approx(last) and f.tick(10.81, 0.5, HOLD).xy == pytest.approx(last)
