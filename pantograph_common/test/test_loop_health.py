"""loop_health: shares and events over a sliding one-second window, and the throttled log."""
from __future__ import annotations

import pytest

from pantograph_common.loop_health import Event, LoopHealth, Share, ThrottledReport, Verdict


def test_a_share_above_the_threshold_over_the_last_window_warns_with_the_figure():
    health = LoopHealth(window=1.0, threshold=0.01)
    assert not health.judge(0.0, [Share("missed", "ticks", 0, 0)]).warn  # no window yet
    ok = health.judge(1.0, [Share("missed", "ticks", 10, 1000)])  # 1 %: not above
    assert not ok.warn and not ok.changed
    bad = health.judge(2.0, [Share("missed", "ticks", 280, 2000, "period p99 4.5 ms")])
    assert bad.warn and bad.changed
    assert bad.message == "missed 27 % of 1000 ticks in the last 1.0 s (period p99 4.5 ms)"
    # the window is the last second only: the old misses do not count any more
    again = health.judge(3.0, [Share("missed", "ticks", 285, 3000, "period p99 1.1 ms")])
    assert not again.warn and again.changed


def test_an_event_in_the_window_warns_and_the_window_tolerates_timer_jitter():
    health = LoopHealth()
    health.judge(0.0, [Event("command watchdog tripped", 0)])
    # 5 % early: the same window
    verdict = health.judge(0.95, [Event("command watchdog tripped", 2)])
    assert verdict.message == "command watchdog tripped 2 times in the last 0.9 s"
    assert not health.judge(1.9, [Event("command watchdog tripped", 2)]).warn


def test_several_problems_are_reported_together():
    health = LoopHealth()
    health.judge(
        0.0, [Share("missed", "ticks", 0, 0), Share("late or rejected", "commands", 0, 0)]
    )
    verdict = health.judge(
        1.0, [Share("missed", "ticks", 50, 1000), Share("late or rejected", "commands", 30, 950)]
    )
    assert verdict.problems == ["missed 5 % of 1000 ticks in the last 1.0 s",
                                "late or rejected 3 % of 950 commands in the last 1.0 s"]


def test_invalid_settings_are_refused():
    with pytest.raises(ValueError):
        LoopHealth(window=0.0)
    with pytest.raises(ValueError):
        LoopHealth(threshold=1.5)


def test_the_report_warns_at_most_once_per_interval_and_says_when_it_is_over():
    health, log = LoopHealth(), ThrottledReport("driver")
    lines = []
    t = 0.0
    health.judge(t, [Share("missed", "ticks", 0, 0)])
    for k in range(1, 11):  # bad for 3 s judged every 0.5 s, then fine for 2 s
        t += 0.5
        verdict = health.judge(t, [Share("missed", "ticks", 100 * min(k, 6), 1000 * k)])
        line = log.report(t, verdict)
        if line:
            lines.append((t, *line))
    warns = [t for t, level, _ in lines if level == "warn"]
    assert all(b - a >= 1.0 - 1e-9 for a, b in zip(warns, warns[1:])) and len(warns) >= 2
    assert "driver cannot hold its rate: missed" in lines[0][2]
    assert lines[-1][1:] == ("info", "driver holds its rate again")


def test_a_rate_at_the_threshold_judged_bad_and_good_by_turns_gives_a_line_or_two_per_interval():
    """The driver judges at 20 Hz: a verdict flapping at every judgement must not log each turn."""
    log = ThrottledReport("driver")
    lines = []
    for k in range(60):  # 3 s, judged every 0.05 s, bad and good by turns
        t = 0.05 * k
        line = log.report(
            t, Verdict(warn=k % 2 == 0, problems=["missed 2 % of 50 ticks"], changed=True)
        )
        if line:
            lines.append((t, *line))
    assert 3 <= len(lines) <= 6, lines
    warns = [t for t, level, _ in lines if level == "warn"]
    assert all(b - a >= 1.0 - 1e-9 for a, b in zip(warns, warns[1:]))
    infos = [t for t, level, _ in lines if level == "info"]
    assert all(
        any(0.999 <= i - w for w in warns if w < i) for i in infos
    ), "an INFO sooner than 1 s after its WARN"
    assert lines[0][1] == "warn"


def test_the_info_comes_once_the_interval_since_the_warn_has_passed():
    log = ThrottledReport("driver")
    bad, good = (
        Verdict(warn=True, problems=["missed 5 %"], changed=True),
        Verdict(warn=False, changed=True),
    )
    assert log.report(0.0, bad)[0] == "warn"
    assert log.report(0.4, good) is None  # good again, but only 0.4 s after the WARN
    assert log.report(0.8, Verdict(warn=False)) is None
    assert log.report(1.0, Verdict(warn=False)) == ("info", "driver holds its rate again")
    assert log.report(1.5, Verdict(warn=False)) is None  # once
