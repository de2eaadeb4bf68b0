"""The timing-fault model of the lockstep simulator (pantograph_sim.timing_faults, issue 14)."""
from __future__ import annotations

import pytest

from pantograph_sim.timing_faults import TimingFaultConfig, TimingFaults

PERIOD = 0.001


def applied_ticks(faults: TimingFaults, ticks: int) -> dict[int, int | None]:
    """Command answering k -> the tick it is handed over at (None: never), by submit and due."""
    seen: dict[int, int | None] = {k: None for k in range(ticks)}
    for m in range(ticks + 200):
        if m < ticks:
            faults.submit(m, m)
        for k in faults.due(m + 1):
            assert seen[k] is None, f"command {k} delivered twice"
            seen[k] = m + 1
    return seen


def test_default_config_injects_nothing_and_applies_at_the_next_tick():
    config = TimingFaultConfig()
    assert not config.active
    faults = TimingFaults(config, PERIOD)
    assert applied_ticks(faults, 100) == {k: k + 1 for k in range(100)}
    assert faults.lost == faults.delayed == faults.jittered == 0


@pytest.mark.parametrize("latency", [0, 1, 2, 3, 7])
def test_fixed_latency_applies_the_command_answering_k_at_k_plus_1_plus_l(latency):
    faults = TimingFaults(TimingFaultConfig(latency_ticks=latency), PERIOD)
    assert applied_ticks(faults, 50) == {k: k + 1 + latency for k in range(50)}
    assert faults.delayed == (50 if latency else 0)


def test_loss_and_jitter_fractions_and_their_combination_with_latency():
    faults = TimingFaults(TimingFaultConfig(latency_ticks=2, loss=0.05, jitter=0.10,
                                            jitter_ticks=1, seed=3), PERIOD)
    seen = applied_ticks(faults, 20000)
    lost = [k for k, m in seen.items() if m is None]
    late = [k for k, m in seen.items() if m == k + 4]
    assert set(m - k for k, m in seen.items() if m is not None) == {3, 4}
    assert 0.04 < len(lost) / 20000 < 0.06
    # jitter is drawn for the commands that are not lost
    assert 0.085 < len(late) / 20000 < 0.115
    assert faults.lost == len(lost) and faults.jittered == len(late)
    assert faults.delivered == 20000 - len(lost) and faults.pending() == 0


def test_same_seed_same_faults_other_seed_other_faults_independent_of_call_order():
    config = TimingFaultConfig(loss=0.2, jitter=0.3, jitter_ticks=2, seed=11)
    a = [TimingFaults(config, PERIOD).fate(k) for k in range(3000)]
    backwards = TimingFaults(config, PERIOD)
    b = [backwards.fate(k) for k in reversed(range(3000))][::-1]
    assert a == b
    other = [TimingFaults(TimingFaultConfig(loss=0.2, jitter=0.3, jitter_ticks=2, seed=12),
                          PERIOD).fate(k)
             for k in range(3000)]
    assert a != other


def test_a_repeated_command_shares_its_fate_and_is_counted_once():
    faults = TimingFaults(TimingFaultConfig(latency_ticks=1, seed=0), PERIOD)
    assert faults.submit(5, "first") == faults.submit(5, "again") == 7
    assert faults.commands == 1
    assert faults.due(7) == ["first", "again"]


def test_a_stall_delivers_every_stalled_command_in_one_burst_at_its_end():
    # stalled from 0.010 s (tick 10) for 5 ticks: the answers to ticks 10..14 arrive together at
    # tick 16 (+ latency), where the answer to tick 14 would have arrived anyway
    faults = TimingFaults(TimingFaultConfig(stall_start=0.010, stall_ticks=5, latency_ticks=1),
                          PERIOD)
    seen = applied_ticks(faults, 40)
    assert [seen[k] for k in range(10, 15)] == [17] * 5
    assert all(seen[k] == k + 2 for k in range(40) if not 10 <= k < 15)
    assert faults.stalled == 5
    # in the burst the oldest comes first, so the newest is the one the safety layer keeps
    burst = TimingFaults(TimingFaultConfig(stall_start=0.010, stall_ticks=5), PERIOD)
    for k in range(10, 15):
        burst.submit(k, k)
    assert burst.due(15) == [] and burst.due(16) == [10, 11, 12, 13, 14]


def test_a_late_command_left_in_the_queue_is_delivered_at_the_next_due_call():
    faults = TimingFaults(TimingFaultConfig(latency_ticks=3), PERIOD)
    faults.submit(0, "a")
    assert faults.due(2) == [] and faults.pending() == 1
    assert faults.due(10) == ["a"]


@pytest.mark.parametrize("field, value, text", [
    ("latency_ticks", -1, "latency_ticks"),
    ("latency_ticks", 1.5, "latency_ticks"),
    ("latency_ticks", True, "latency_ticks"),
    ("loss", 1.0, "loss"),
    ("loss", -0.1, "loss"),
    ("loss", float("nan"), "loss"),
    ("jitter", 1.5, "jitter"),
    ("jitter_ticks", 0, "jitter_ticks"),
    ("stall_start", -1.0, "stall_start"),
    ("stall_start", float("inf"), "stall_start"),
    ("stall_ticks", -3, "stall_ticks"),
    ("seed", -1, "seed"),
    ("seed", "x", "seed"),
])
def test_invalid_configuration_is_refused_naming_the_field(field, value, text):
    with pytest.raises(ValueError, match=f"timing_faults.{text}"):
        TimingFaultConfig(**{field: value})


def test_unknown_field_and_bad_period_are_refused():
    with pytest.raises(ValueError, match="unknown timing_faults field.*latency"):
        TimingFaultConfig.from_mapping({"latency": 2})
    with pytest.raises(ValueError, match="period"):
        TimingFaults(TimingFaultConfig(), 0.0)
    with pytest.raises(ValueError, match="tick"):
        TimingFaults(TimingFaultConfig(), PERIOD).fate(-1)


def test_restart_repeats_the_fault_sequence_from_the_reset_tick():
    """A reset plant restarts the faults (sim/reset).

    The ticks after ``restart(origin)`` get the faults a fresh model gives from tick 0, stall
    included, and the queue is dropped.
    """
    config = TimingFaultConfig(latency_ticks=1, loss=0.3, jitter=0.3, jitter_ticks=2,
                               stall_start=0.01,
                               stall_ticks=5, seed=7)
    fresh = TimingFaults(config, 0.001)
    expected = [fresh.fate(k) for k in range(200)]
    used = TimingFaults(config, 0.001)
    for k in range(1234):
        used.submit(k, k)
    assert used.pending() > 0
    used.restart(1234)
    assert used.pending() == 0
    shifted = [used.fate(1234 + k) for k in range(200)]
    assert shifted == [None if f is None else f + 1234 for f in expected]
    assert used.fate(1000) is None, \
        "a command answering a tick before the restart is never applied"
    with pytest.raises(ValueError):
        used.restart(-1)
