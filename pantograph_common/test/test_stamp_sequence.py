"""StampSequence and stamp_ns (node_support).

The ordering rules the observer and the controller apply to their input stamps (issue 9,
RELIABILITY.md bugs 1 and 2).
"""
from builtin_interfaces.msg import Time

from pantograph_common.node_support import StampSequence, stamp_ns

MS = 1_000_000


def feed(seq: StampSequence, stamps: list[int]) -> list[str]:
    out = []
    for ns in stamps:
        order = seq.classify(ns)
        if order in ("next", "restart"):
            seq.accept(ns)
        out.append(order)
    return out


def test_stamp_ns_takes_negative_seconds_without_raising():
    assert stamp_ns(Time(sec=-1, nanosec=5)) == -1_000_000_000 + 5
    assert stamp_ns(Time(sec=2, nanosec=3)) == 2_000_000_003


def test_normal_repeat_and_single_out_of_order_stamps():
    seq = StampSequence()
    assert feed(seq, [0, MS, MS, 2 * MS, MS, 3 * MS]) == [
        "next", "next", "repeat", "next", "invalid", "next",
    ]
    assert seq.last_ns == 3 * MS


def test_negative_stamps_are_invalid_even_first():
    assert feed(StampSequence(), [-5, 0]) == ["invalid", "next"]


def test_a_clock_restarted_long_ago_is_a_restart_at_once():
    seq = StampSequence(restart_gap=1.0)
    assert feed(seq, [5000 * MS, 0, MS]) == ["next", "restart", "next"]


def test_a_clock_restarted_recently_is_taken_at_the_fifth_older_stamp_in_a_row():
    seq = StampSequence(restart_gap=1.0, restart_run=5)
    orders = feed(seq, [800 * MS] + [k * MS for k in range(7)])
    assert orders == ["next"] + ["invalid"] * 4 + ["restart", "next", "next"]


def test_older_stamps_that_do_not_increase_never_restart():
    seq = StampSequence(restart_run=3)
    orders = feed(seq, [800 * MS] + [5 * MS] * 6)
    assert orders == ["next"] + ["invalid"] * 6


def test_one_far_future_stamp_costs_two_restarts_and_no_stall():
    seq = StampSequence()
    hour = 3600 * 1000 * MS
    orders = feed(seq, [0, MS, hour, 2 * MS, 3 * MS])
    assert orders == ["next", "next", "restart", "restart", "next"]
