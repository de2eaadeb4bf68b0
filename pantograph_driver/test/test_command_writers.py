"""One writer of cmd_voltage at a time.

The rule (command_writers.WriterGuard) and the safety layer's inhibition it drives (issue 18, item
4). Pure core, no ROS.
"""
import math

import pytest

from pantograph_driver.command_writers import CONFIRM_TICKS, HISTORY, WriterGuard
from pantograph_driver.safety import SafetyConfig, SafetyLayer, SafetyState

MS = 1_000_000  # ns
AGE = 50 * MS  # max_command_age


def two_writers():
    return ["/pantograph/controller", "/pantograph/controller"]


def confirm(g: WriterGuard, now: float, writers, first_tick: int = 0):
    """Give evidence on CONFIRM_TICKS ticks (1 ms apart) at steady time ``now``.

    Return the last update's result.
    """
    result = None
    for k in range(CONFIRM_TICKS):
        result = g.update(now, True, writers, (first_tick + k) * MS)
    return result


def test_one_writer_answering_each_tick_once_is_no_evidence():
    g = WriterGuard()
    for k in range(100):
        assert not g.observe(k * MS, (0.1 * k, -0.1 * k), k * MS, AGE)
    assert g.evidence == 0


def test_a_lockstep_repeat_with_the_same_answer_is_no_evidence():
    g = WriterGuard()
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert g.evidence == 0


def test_in_a_conflict_a_second_answer_with_the_same_voltages_is_evidence_too():
    g = WriterGuard(graph_interval=0.0)
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert g.observe(5 * MS, (0.0, 0.0), 5 * MS, AGE)
    confirm(g, 0.0, two_writers)
    assert g.active
    assert not g.observe(6 * MS, (0.0, 0.0), 6 * MS, AGE)
    assert g.observe(6 * MS, (0.0, 0.0), 6 * MS, AGE)  # both restarted from 0 V: still two


def test_in_a_conflict_one_answer_per_publication_of_a_repeated_tick_is_no_evidence():
    """Lockstep: the driver published tick 6 ms twice (a repeat); the one writer answers each."""
    g = WriterGuard(graph_interval=0.0)
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert g.observe(5 * MS, (0.0, 0.0), 5 * MS, AGE)
    confirm(g, 0.0, two_writers)
    g.published(6 * MS)
    g.published(6 * MS)
    assert not g.observe(6 * MS, (0.5, 0.5), 6 * MS, AGE)
    assert not g.observe(6 * MS, (0.5, 0.5), 6 * MS, AGE)  # the answer to the repeat
    assert g.observe(6 * MS, (0.5, 0.5), 6 * MS, AGE)  # a third answer alike: a second writer


def test_in_a_conflict_a_late_second_answer_is_evidence_too():
    g = WriterGuard(graph_interval=0.0)
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert g.observe(5 * MS, (0.0, 0.0), 5 * MS, AGE)
    confirm(g, 0.0, two_writers)
    # 100 ms late: one writer lags, still two
    assert g.observe(5 * MS, (3.0, 3.0), 5 * MS + 2 * AGE, AGE)


def test_a_second_different_answer_to_a_tick_is_evidence():
    g = WriterGuard()
    assert not g.observe(5 * MS, (1.0, 2.0), 5 * MS, AGE)
    assert g.observe(5 * MS, (0.0, 0.0), 6 * MS, AGE)  # arrives after the next tick: still counts
    assert g.evidence == 1


@pytest.mark.parametrize("stamp", [-1 * MS, 100 * MS - AGE - 1, 100 * MS + 1])
def test_answers_that_cannot_act_are_no_evidence(stamp):
    """Stale (older than max_command_age) or from the future: the safety layer refuses them."""
    g = WriterGuard()
    newest = 100 * MS
    assert not g.observe(stamp, (1.0, 1.0), newest, AGE)
    assert not g.observe(stamp, (2.0, 2.0), newest, AGE)
    assert g.evidence == 0


def test_nonfinite_answers_are_no_evidence():
    g = WriterGuard()
    assert not g.observe(5 * MS, (math.nan, 0.0), 5 * MS, AGE)
    assert not g.observe(5 * MS, (math.nan, 0.0), 5 * MS, AGE)


def test_conflict_needs_two_writers_in_the_graph_and_names_them():
    g = WriterGuard(timeout=0.2, graph_interval=0.0)
    assert confirm(g, 0.0, lambda: ["/pantograph/controller"]) is None  # a lingering single writer
    assert not g.active and g.unconfirmed == CONFIRM_TICKS
    kind, reason = g.update(0.01, True,
                            lambda: ["/pantograph/controller", "/pantograph/open_loop"], 7 * MS)
    assert kind == "conflict" and g.active and g.conflicts == 1
    assert "2 writers" in reason and "/pantograph/open_loop" in reason and "0 V" in reason
    assert g.status()["writer_conflict"] == reason


def test_conflict_is_one_event_while_evidence_goes_on_and_ends_after_the_timeout():
    g = WriterGuard(timeout=0.2, graph_interval=0.0)
    calls = []

    def writers():
        calls.append(1)
        return two_writers()

    assert confirm(g, 0.0, writers)[0] == "conflict"
    for k in range(1, 100):  # evidence every ms: no new event, the graph is not asked again
        assert g.update(k * 1e-3, True, writers) is None
    assert len(calls) == 1 and g.conflicts == 1
    assert g.update(0.099 + 0.19, False, writers) is None  # within the timeout: still on
    kind, reason = g.update(0.099 + 0.21, False, writers)
    assert kind == "conflict over" and not g.active and "one writer" in reason
    assert g.status()["writer_conflict"] == ""
    # a new conflict is a new event
    assert confirm(g, 0.5, writers, first_tick=500)[0] == "conflict"
    assert g.conflicts == 2


def test_the_graph_is_asked_at_most_every_graph_interval():
    g = WriterGuard(graph_interval=0.05)
    calls = []

    def one():
        calls.append(1)
        return ["/pantograph/controller"]

    for k in range(100):
        g.update(k * 1e-3, True, one, k * MS)
    assert len(calls) == 2  # at 0.002 s (the third tick with evidence) and 0.052 s


def test_a_restarted_writer_answering_the_killed_ones_last_tick_is_no_conflict():
    """A controller restarted after a kill answers its predecessor's last tick.

    The killed one answered it last (a lockstep repeat), while the killed one's endpoint still
    lingers in the graph.
    """
    g = WriterGuard(graph_interval=0.0)
    for k in range(10):  # the killed controller's last answers
        assert not g.observe(k * MS, (1.0, 1.0), k * MS, AGE)
    evidence = g.observe(9 * MS, (0.0, 0.0), 9 * MS, AGE)  # the restarted one, from 0 V
    assert evidence
    assert g.update(0.0, evidence, two_writers, 9 * MS) is None and not g.active
    for k in range(10, 100):  # then it alone answers every tick
        assert not g.observe(k * MS, (0.1, 0.1), k * MS, AGE)
    assert not g.active and g.unconfirmed == 1


def test_evidence_ticks_further_apart_than_the_history_start_no_conflict():
    g = WriterGuard(graph_interval=0.0)
    for k in range(2 * CONFIRM_TICKS):
        assert g.update(k * 0.01, True, two_writers, k * 2 * HISTORY) is None
    assert not g.active


def test_a_restarted_time_forgets_the_answers_of_the_run_before():
    """After sim/reset the stamps start again from 0.

    The new run's answers are no evidence against the old run's (the driver calls reset when its
    time goes back).
    """
    g = WriterGuard()
    for k in range(50):
        g.observe(k * MS, (1.0, 1.0), k * MS, AGE)
    g.reset()
    for k in range(50):
        assert not g.observe(k * MS, (2.0, 2.0), k * MS, AGE)
    assert g.evidence == 0


def test_bad_timeout_is_refused():
    for bad in (0.0, -1.0, math.nan, math.inf, True, "1"):
        with pytest.raises(ValueError, match="timeout"):
            WriterGuard(timeout=bad)


# ------------------------------------------------------------------ the safety layer's inhibition
def enabled_layer() -> SafetyLayer:
    s = SafetyLayer(SafetyConfig(slew_rate=math.inf, watchdog_periods=5, period=0.001))
    s.output(0.0, (0.0, 0.0))
    assert s.enable(True)
    return s


def test_inhibit_gives_0V_refuses_commands_and_lifting_it_resumes_with_the_next_command():
    s = enabled_layer()
    assert s.submit_command((3.0, -3.0), 0.0)
    assert list(s.output(0.001, (0.0, 0.0))) == [3.0, -3.0]
    s.inhibit("2 writers on cmd_voltage")
    # at once, not slewed, the held command gone
    assert list(s.output(0.002, (0.0, 0.0))) == [0.0, 0.0]
    assert not s.submit_command((3.0, -3.0), 0.002)
    assert s.rejected_conflict == 1 and "2 writers" in s.last_rejection
    assert s.state is SafetyState.ENABLED and s.status()["inhibited"] == "2 writers on cmd_voltage"
    # no watchdog trip while inhibited: the conflict is the reason for the 0 V
    for k in range(3, 20):
        assert list(s.output(k * 1e-3, (0.0, 0.0))) == [0.0, 0.0]
    assert s.watchdog_trips == 0
    s.inhibit(None)
    assert s.inhibited is None
    assert list(s.output(0.020, (0.0, 0.0))) == [0.0, 0.0]  # nothing held from before
    assert s.submit_command((1.0, 1.0), 0.020)
    assert list(s.output(0.021, (0.0, 0.0))) == [1.0, 1.0]


def test_inhibit_does_not_unlatch_and_refuses_a_bad_reason():
    s = enabled_layer()
    s.estop("test")
    s.inhibit("x")
    s.inhibit(None)
    assert s.state is SafetyState.ESTOPPED
    with pytest.raises(ValueError, match="reason"):
        s.inhibit(3)
