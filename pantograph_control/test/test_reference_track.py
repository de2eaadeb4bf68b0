"""controller_loop.ReferenceTrack: the joint references by their stamps, the reference at a time.

Between two references the cubic Hermite through both (exact for a cubic), after the newest the
newest carried forward (reference_at), a reference replaces those stamped at or after it, an
unstamped one all of them. Pure: no ROS.
"""
import numpy as np
import pytest

from pantograph_control.controller_loop import (MAX_EXTRAPOLATION, MAX_INTERPOLATION_NS,
                                                REFERENCE_HISTORY, ReferenceTrack, hermite,
                                                reference_at)

MS = 1_000_000
T0 = 7 * 10**9
# a cubic per joint: q(t) = c0 + c1 t + c2 t^2 + c3 t^3 (t in s from T0)
C = np.array([[0.1, 0.8, -3.0, 40.0], [-0.2, -0.5, 6.0, -25.0]])


def cubic(ns: int) -> tuple:
    t = (ns - T0) * 1e-9
    q = C[:, 0] + C[:, 1] * t + C[:, 2] * t**2 + C[:, 3] * t**3
    v = C[:, 1] + 2 * C[:, 2] * t + 3 * C[:, 3] * t**2
    a = 2 * C[:, 2] + 6 * C[:, 3] * t
    return q, v, a


def track_of(*stamps: int) -> ReferenceTrack:
    track = ReferenceTrack()
    for ns in stamps:
        track.add(ns, cubic(ns))
    return track


def test_between_two_references_the_hermite_is_exact_for_a_cubic():
    track = track_of(T0, T0 + 5 * MS, T0 + 10 * MS, T0 + 15 * MS)
    for ns in range(T0, T0 + 15 * MS, MS // 4):
        q, v, a = track.at(ns)
        q_true, v_true, a_true = cubic(ns)
        np.testing.assert_allclose(q, q_true, atol=1e-13)
        np.testing.assert_allclose(v, v_true, atol=1e-10)
        # the acceleration is linear between the two: exact for the cubic's linear acceleration
        np.testing.assert_allclose(a, a_true, atol=1e-9)


def test_at_a_reference_s_stamp_it_is_that_reference():
    track = track_of(T0, T0 + 5 * MS)
    for ns in (T0, T0 + 5 * MS):
        for got, want in zip(track.at(ns), cubic(ns)):
            np.testing.assert_allclose(got, want, atol=1e-15)


def test_it_beats_carrying_the_earlier_reference_forward_across_a_turn():
    """A reversal between two references: the interpolation is closer than the extrapolation."""
    track = track_of(T0, T0 + 20 * MS)
    mid = T0 + 12 * MS
    truth = cubic(mid)[0]
    interpolated = track.at(mid)[0]
    carried = reference_at(cubic(T0), T0, mid)[0]
    assert np.abs(interpolated - truth).max() < 1e-12 < np.abs(carried - truth).max()


def test_after_the_newest_it_is_carried_forward_and_before_the_oldest_held():
    track = track_of(T0, T0 + 5 * MS)
    later = T0 + 9 * MS
    for got, want in zip(track.at(later), reference_at(cubic(T0 + 5 * MS), T0 + 5 * MS, later)):
        np.testing.assert_array_equal(got, want)
    stale = T0 + 5 * MS + round(MAX_EXTRAPOLATION * 1e9) + MS
    np.testing.assert_array_equal(track.at(stale)[0], cubic(T0 + 5 * MS)[0])  # held
    np.testing.assert_array_equal(track.at(T0 - MS)[0], cubic(T0)[0])


def test_references_too_far_apart_are_not_interpolated():
    gap = MAX_INTERPOLATION_NS + MS
    track = track_of(T0, T0 + gap)
    at = T0 + 10 * MS
    for got, want in zip(track.at(at), reference_at(cubic(T0), T0, at)):
        np.testing.assert_array_equal(got, want)


def test_a_reference_replaces_those_stamped_at_or_after_it():
    """A path stopped or left: what the ik sent ahead of it no longer holds."""
    track = track_of(T0, T0 + 5 * MS, T0 + 10 * MS, T0 + 15 * MS)
    stop = (np.array([0.3, 0.3]), np.zeros(2), np.zeros(2))
    track.add(T0 + 10 * MS, stop)
    assert track.latest is stop and track.latest_stamp == T0 + 10 * MS
    np.testing.assert_array_equal(track.at(T0 + 14 * MS)[0], stop[0])  # held, not the old path
    # between the one before and the stop: interpolated towards the stop
    q = track.at(T0 + 8 * MS)[0]
    assert np.all(np.abs(q - stop[0]) < np.abs(cubic(T0 + 8 * MS)[0] - stop[0]))


def test_an_unstamped_reference_or_a_hold_replaces_them_all():
    track = track_of(T0, T0 + 5 * MS)
    track.add(0, cubic(T0 + 20 * MS))
    assert track.latest_stamp == 0
    np.testing.assert_array_equal(track.at(T0 + 2 * MS)[0], cubic(T0 + 20 * MS)[0])
    track = track_of(T0, T0 + 5 * MS)
    track.hold(np.array([0.05, -0.05]))
    q, v, a = track.at(T0 + 2 * MS)
    np.testing.assert_array_equal(q, [0.05, -0.05])
    assert not v.any() and not a.any()


def test_it_keeps_a_bounded_history():
    track = track_of(*(T0 + k * 5 * MS for k in range(3 * REFERENCE_HISTORY)))
    first_kept = T0 + (2 * REFERENCE_HISTORY) * 5 * MS
    np.testing.assert_array_equal(track.at(T0)[0], cubic(first_kept)[0])  # older ones dropped


def test_ahead_gives_each_joint_its_own_lead():
    track = track_of(T0, T0 + 5 * MS, T0 + 10 * MS, T0 + 15 * MS, T0 + 20 * MS)
    q, v, a = track.ahead(T0, (4 * MS, 12 * MS))
    np.testing.assert_allclose([q[0], q[1]], [cubic(T0 + 4 * MS)[0][0],
                                              cubic(T0 + 12 * MS)[0][1]], atol=1e-13)
    same = track.ahead(T0, (7 * MS, 7 * MS))
    for got, want in zip(same, track.at(T0 + 7 * MS)):
        np.testing.assert_array_equal(got, want)


def test_an_empty_track_has_no_reference():
    track = ReferenceTrack()
    assert track.latest is None and track.latest_stamp == 0


@pytest.mark.parametrize("f", [0.0, 0.25, 0.5, 1.0])
def test_hermite_meets_both_ends_with_their_slopes(f):
    first = (np.array([0.0, 1.0]), np.array([1.0, -1.0]), np.array([0.0, 2.0]))
    second = (np.array([1.0, 0.0]), np.array([0.0, 3.0]), np.array([4.0, 0.0]))
    q, v, a = hermite(first, second, 0.5, f)
    if f == 0.0:
        np.testing.assert_allclose(q, first[0]), np.testing.assert_allclose(v, first[1])
    if f == 1.0:
        np.testing.assert_allclose(q, second[0]), np.testing.assert_allclose(v, second[1])
    np.testing.assert_allclose(a, first[2] + f * (second[2] - first[2]))
