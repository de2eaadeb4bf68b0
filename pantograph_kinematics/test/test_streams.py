"""The ik node's stream helpers: feed-forward from a reference stream, decimation by stamps."""

import math

import numpy as np
import pytest

from pantograph_kinematics.streams import JointFeedForward, StampDecimator, TimedPath


def feed(ff: JointFeedForward, times, qa, qb):
    return np.array([ff.update(float(t), float(a), float(b)) for t, a, b in zip(times, qa, qb)])


@pytest.mark.parametrize("rate", [1000.0, 200.0])
def test_feedforward_is_exact_for_a_quadratic_stream_at_its_stamps(rate):
    """V and a at the stamp of each reference (not half a step earlier), at 1 kHz and 200 Hz."""
    t = 3.0 + np.arange(12) / rate
    qa = 0.1 + 0.4 * (t - 3.0) + 1.5 * (t - 3.0) ** 2
    qb = -0.2 - 0.7 * (t - 3.0) - 0.8 * (t - 3.0) ** 2
    out = feed(JointFeedForward(max_step_gap=0.025), t, qa, qb)
    np.testing.assert_array_equal(out[0], 0.0)
    # two references: the backward difference, no acceleration
    np.testing.assert_allclose(
        out[1, :2], [(qa[1] - qa[0]) * rate, (qb[1] - qb[0]) * rate], rtol=1e-9
    )
    np.testing.assert_array_equal(out[1, 2:], 0.0)
    # from three on: the exact derivatives at the stamp
    np.testing.assert_allclose(out[2:, 0], 0.4 + 3.0 * (t[2:] - 3.0), atol=1e-7)
    np.testing.assert_allclose(out[2:, 1], -0.7 - 1.6 * (t[2:] - 3.0), atol=1e-7)
    np.testing.assert_allclose(out[2:, 2], 3.0, atol=1e-4)
    np.testing.assert_allclose(out[2:, 3], -1.6, atol=1e-4)
    # the plain backward difference lags by half a step: the new estimate is closer
    lag = abs((qa[5] - qa[4]) * rate - (0.4 + 3.0 * (t[5] - 3.0)))
    assert abs(out[5, 0] - (0.4 + 3.0 * (t[5] - 3.0))) < 1e-3 * lag


def test_feedforward_on_a_sine_with_uneven_spacing():
    times = np.cumsum(np.r_[1.0, np.tile([0.004, 0.006, 0.005], 20)])
    q = np.sin(2.0 * times)
    out = feed(JointFeedForward(max_step_gap=0.01), times, q, -q)
    np.testing.assert_allclose(out[3:, 0], 2.0 * np.cos(2.0 * times[3:]), atol=2e-4)
    np.testing.assert_allclose(out[3:, 1], -2.0 * np.cos(2.0 * times[3:]), atol=2e-4)
    np.testing.assert_allclose(out[3:, 2], -4.0 * np.sin(2.0 * times[3:]), atol=0.05)


def test_feedforward_gap_old_stamp_and_jump_start_afresh():
    ff = JointFeedForward(max_step_gap=0.01, max_joint_speed=20.0)
    for k in range(3):
        ff.update(1.0 + 0.001 * k, 0.001 * k, 0.0)
    # a gap: a new set point
    assert ff.update(1.0 + 0.002 + 0.0101, 0.0, 0.0) == (0.0, 0.0, 0.0, 0.0)
    assert ff.update(1.03, 0.0, 0.0) == (0.0, 0.0, 0.0, 0.0)  # and again, 17.9 ms later
    assert ff.update(1.031, 0.001, 0.0)[0] == pytest.approx(1.0)
    assert ff.update(1.031, 0.5, 0.0) == (0.0, 0.0, 0.0, 0.0)  # the same stamp again: afresh
    assert ff.update(1.032, 0.5 + 0.1, 0.0) == (0.0, 0.0, 0.0, 0.0)  # 100 rad/s: a jump
    va, vb, aa, ab = ff.update(1.033, 0.6 + 0.001, -0.002)  # continues from the jump's point
    assert (va, vb, aa, ab) == (pytest.approx(1.0), pytest.approx(-2.0), 0.0, 0.0)


def test_a_new_set_point_just_after_another_stream_is_a_jump_not_thousands_of_rad_per_s2():
    """The main job's next experiment.

    A hold 7 ms after the previous path's last reference, at a point 0.1 rad away (14 rad/s: under
    max_joint_speed), implies ~4000 rad/s^2 with the two references before it: a set-point jump,
    not a feed-forward that throws the arm.
    """
    ff = JointFeedForward(max_step_gap=0.025, max_joint_speed=20.0)
    for k in range(3):
        ff.update(3.39 + 0.005 * k, -0.08 + 0.001 * k, 0.0)
    assert ff.update(3.407, 0.0, 0.0) == (0.0, 0.0, 0.0, 0.0)
    va, vb, aa, ab = ff.update(3.412, 0.0005, 0.0)  # the new stream goes on from the hold
    assert (va, aa) == (pytest.approx(0.1), 0.0)


def test_feedforward_configure_refuses_bad_limits_and_keeps_the_old_ones():
    ff = JointFeedForward(0.02, 30.0)
    for bad in (0.0, -1.0, math.nan, math.inf, "0.1", True, None):
        with pytest.raises(ValueError, match="max_step_gap"):
            ff.configure(bad, 10.0)
        with pytest.raises(ValueError, match="max_joint_speed"):
            ff.configure(0.01, bad)
    assert (ff.max_step_gap, ff.max_joint_speed) == (0.02, 30.0)
    ff.configure(0.05, 5)
    assert (ff.max_step_gap, ff.max_joint_speed) == (0.05, 5.0)


def test_decimator_passes_one_in_ten_of_a_1khz_stream_at_100hz_by_the_stamps():
    dec = StampDecimator(10_000_000)  # ns
    t0 = 1_797_000_000_000_000_000
    passed = [k for k in range(101) if dec.due(t0 + k * 1_000_000)]
    assert passed == list(range(0, 101, 10))
    # the same stamp again (lockstep asking again) is not due twice
    assert not dec.due(t0 + 100 * 1_000_000)


def test_decimator_passes_every_message_of_a_slower_jittery_stream():
    rng = np.random.default_rng(3)
    stamps = np.cumsum(0.005 + rng.uniform(-4e-4, 4e-4, 200))  # 200 Hz, +-0.4 ms jitter
    dec = StampDecimator(0.005)
    assert all(dec.due(float(s)) for s in stamps)
    # at 1 kHz with a 5 ms period: every 5th, a preview per MPC period
    dec = StampDecimator(0.005)
    passed = [k for k in range(50) if dec.due(100.0 + 0.001 * k)]
    assert passed == list(range(0, 50, 5))


def test_decimator_restart_zero_period_and_bad_period():
    dec = StampDecimator(10)
    assert dec.due(100) and not dec.due(101)
    assert dec.due(50)  # older than the last: a restarted clock
    assert not dec.due(55) and dec.due(60)
    every = StampDecimator(0)
    assert all(every.due(s) for s in (5, 5, 6, 1))
    for bad in (-1, math.nan, math.inf, "1", True):
        with pytest.raises(ValueError, match="period"):
            dec.configure(bad)
    assert dec.period == 10
    dec.configure(None)
    assert dec.period == 0 and dec.due(61)


def circle_path(period=0.005, t0=1000.0):
    from pantograph_kinematics import paths

    tr = paths.circle(revolutions=1.0, sample_period=period)
    return tr, TimedPath((t0 + tr.t).tolist(), tr.xy.tolist()), t0


def test_timed_path_feedforward_is_centred_and_matches_the_exact_joint_references():
    tr, path, t0 = circle_path()
    times = np.linspace(0.5, tr.duration - 0.5, 97)
    exact = tr.sample_many(times)
    out = np.array([path.feedforward(t0 + t, *xy) for t, xy in zip(times, exact.xy)])
    np.testing.assert_allclose(out[:, :2], exact.qd, atol=2e-4)   # rad/s, |qd| ~ 0.2
    np.testing.assert_allclose(out[:, 2:], exact.qdd, atol=2e-2)  # rad/s^2, |qdd| ~ 0.3
    # backward differences of the same 200 Hz stream are further off in acceleration (lag)
    ff = JointFeedForward(max_step_gap=0.025)
    stream_t = np.arange(0.4, tr.duration - 0.4, 0.005)
    q = tr.sample_many(stream_t).q
    backward = feed(ff, t0 + stream_t, q[:, 0], q[:, 1])
    centred = np.array([path.feedforward(t0 + t, *tr.position_xy(t)) for t in stream_t])
    truth = tr.sample_many(stream_t).qdd
    assert np.abs(centred[3:, 2:] - truth[3:]).max() < np.abs(backward[3:, 2:] - truth[3:]).max()


def test_timed_path_holds_its_end_points_and_refuses_references_off_the_path():
    tr, path, t0 = circle_path()
    assert path.position(t0 - 5.0) == tuple(tr.xy[0].tolist())
    assert path.position(t0 + tr.duration + 5.0) == tuple(tr.xy[-1].tolist())
    # at rest after the end: no feed-forward
    np.testing.assert_allclose(
        path.feedforward(t0 + tr.duration + 1.0, *tr.xy[-1]), 0.0, atol=1e-12
    )
    x, y = tr.position_xy(1.0)
    assert path.feedforward(t0 + 1.0, x + 1e-4, y) is None  # a reference from elsewhere
    assert path.feedforward(t0 + 1.0, x, y) is not None


@pytest.mark.parametrize("times, xy, match", [
    ([0.0], [(0.15, 0.15)], "2 poses"),
    ([0.0, 1.0], [(0.15, 0.15)], "2 poses"),
    ([0.0, 0.0], [(0.15, 0.15), (0.15, 0.15)], "increasing"),
    ([0.0, math.nan], [(0.15, 0.15), (0.15, 0.15)], "increasing"),
    ([0.0, 1.0], [(0.15, 0.15), (math.inf, 0.15)], "finite"),
])
def test_timed_path_refuses_bad_input(times, xy, match):
    with pytest.raises(ValueError, match=match):
        TimedPath(times, xy)
