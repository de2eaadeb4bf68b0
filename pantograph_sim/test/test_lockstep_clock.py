"""The simulator's lockstep clock (pantograph_sim.lockstep) and its parameters.

An unanswered tick is repeated after the timeout, then advanced (a missed tick) after the retries;
held, nothing happens; the simulated time of tick k is k periods. The simulator's schema is the
driver's with its clock's parameters, whose defaults are the ones the simulator always had.
"""
from __future__ import annotations

from pantograph_sim.lockstep import LockstepClock, simulated_time


def test_an_unanswered_tick_is_repeated_then_advanced_and_nothing_while_held():
    clock = LockstepClock(0.002, 40, timeout=0.2, retries=2, wall=0.0)
    assert clock.begin_tick(1.0, first=True) == 1
    assert clock.watch(1.1) is None
    assert [clock.watch(t) for t in (1.25, 1.5, 1.75)] == ["repeat", "repeat", "advance"]
    assert clock.missed == 1
    assert clock.begin_tick(5.0, first=False) == 1 and clock.periods == [3.5]
    assert clock.periods == [3.5]  # since the last repeat
    clock.hold(True, 6.0)
    assert clock.held and clock.watch(100.0) is None
    clock.hold(False, 100.0)
    assert clock.watch(100.3) == "repeat"


def test_the_simulated_time_of_tick_k_is_k_periods():
    assert simulated_time(0, 0.002) == (0.0, 0)
    assert simulated_time(1500, 0.002) == (round(1500 * 0.002 * 1e9) * 1e-9, 3_000_000_000)


def test_the_simulator_schema_is_the_drivers_with_its_clock():
    from pantograph_driver.driver_node import driver_node_schema
    from pantograph_sim.simulator_node import simulator_node_schema

    sim, driver = simulator_node_schema(), driver_node_schema()
    d = sim.defaults()
    assert d["backend"] == "sim" and d["mode"] == "realtime"
    assert (d["lockstep_timeout"], d["lockstep_retries"]) == (0.2, 10)
    assert sim.check("mode", "lockstep") is None and driver.check("mode", "lockstep") is not None
    assert {f"timing_faults.{k}" for k in ("latency_ticks", "loss", "jitter", "jitter_ticks",
                                           "stall_start", "stall_ticks", "seed")} <= set(d)
    assert set(driver.specs) <= set(sim.specs)
    assert list(sim.specs)[:3] == ["backend", "rate", "mode"]
