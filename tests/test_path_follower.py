"""PathFollower (pantograph_kinematics/path_following.py), the trajectory generator's pure core.

The holds it sets when the measurements are lost and when they come back, on a clock of plain
seconds (no ROS).
"""
from __future__ import annotations

import numpy as np

from pantograph_kinematics.path_following import PathFollower
from pantograph_kinematics.paths import circle
from pantograph_kinematics.workspace import Workspace

TIMEOUT = 0.5  # measurement_timeout [s]
HOLD_TIME = 0.05  # hold_time [s]
PERIOD = 0.005  # the generator's 200 Hz


def running_circle() -> tuple[PathFollower, float]:
    """Return (follower, now): a follower 1 s into a 20-revolution circle, joint_states coming."""
    follower = PathFollower(Workspace())
    follower.begin(circle(center=(0.1524, 0.1524), revolutions=20.0), 0.0, HOLD_TIME)
    now = 0.0
    while now < 1.0:
        follower.joint_states += 1
        follower.on_end_effector(0.17, 0.15, now, now, HOLD_TIME)
        assert follower.tick(now, TIMEOUT, HOLD_TIME) is not None
        now += PERIOD
    return follower, now


def lose_measurements(follower: PathFollower, now: float) -> float:
    """Ticks without joint_states until the abort's hold has gone quiet; the time then."""
    lost = None
    while lost is None:
        tick = follower.tick(now, TIMEOUT, HOLD_TIME)
        if tick is not None and tick.lost:
            lost = tick
        now += PERIOD
    assert np.allclose(lost.xy, (0.17,
                                 0.15)), "the abort holds where the end effector was last measured"
    while follower.tick(now, TIMEOUT, HOLD_TIME) is not None:
        now += PERIOD
    return now + 3.0  # a long partition


def test_the_hold_where_the_measurements_come_back_is_published_once_they_are_back():
    follower, now = running_circle()
    now = lose_measurements(follower, now)
    follower.joint_states += 1
    held, _ = follower.on_end_effector(0.171, 0.153, now, now, HOLD_TIME)
    assert np.allclose(held, (0.171, 0.153))
    tick = follower.tick(now + PERIOD, TIMEOUT, HOLD_TIME)
    assert tick is not None and np.allclose(tick.xy, held) and not tick.lost


def test_a_hold_set_between_ticks_is_published_even_when_the_next_tick_comes_after_its_time():
    """The generator starved: its next tick comes after hold_time passed since the hold was set.

    (Seen: the loop's nodes at SCHED_FIFO, the generator at normal priority on two busy cores). The
    hold still goes out, once, then the stream is quiet.
    """
    follower, now = running_circle()
    now = lose_measurements(follower, now)
    follower.joint_states += 1
    held, _ = follower.on_end_effector(0.171, 0.153, now, now, HOLD_TIME)
    late = now + 4 * HOLD_TIME
    tick = follower.tick(late, TIMEOUT, HOLD_TIME)
    assert tick is not None and np.allclose(tick.xy, held), (
        "the hold where the end effector is never went out")
    assert follower.tick(late + PERIOD, TIMEOUT,
                         HOLD_TIME) is None, "a hold past its time goes out only once"
    assert not follower.active
