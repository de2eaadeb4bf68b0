"""The servo driver runs in real time only: the simulator's clock parameters are refused.

``mode: lockstep``, ``lockstep_timeout``, ``lockstep_retries`` and ``timing_faults.*`` are the
simulator's (pantograph_sim); the driver's schema does not declare them and the driver node refuses
them with a reason that names the simulator.
"""
from __future__ import annotations

import pytest

from pantograph_driver.loop_timing import TickClock, refuse_simulated_time


def test_the_simulators_parameters_are_refused_naming_the_simulator():
    refuse_simulated_time({"mode": "realtime", "rate": 500.0, "quanser.board": "q2_usb"},
                          "quanser")
    with pytest.raises(ValueError, match="mode 'lockstep'.*pantograph_sim simulator.*'quanser'"):
        refuse_simulated_time({"mode": "lockstep"}, "quanser")
    with pytest.raises(ValueError, match=r"lockstep_timeout, timing_faults\.loss: .*simulator"):
        refuse_simulated_time({"timing_faults.loss": 0.1, "lockstep_timeout": 0.1}, "quanser")


def test_the_driver_schema_has_no_simulated_time():
    from pantograph_driver.driver_node import driver_node_schema

    schema = driver_node_schema()
    assert not [name for name in schema.specs if name.startswith(("lockstep", "timing_faults"))]
    assert schema.check("mode", "lockstep") is not None
    assert schema.check("mode", "realtime") is None
    assert "sim" not in schema.specs["backend"].description.replace("simulator", "")


def test_the_real_time_clock_catches_up_late_ticks():
    clock = TickClock(0.01, 40, wall=5.0)
    assert clock.begin_tick(10.0, first=True) == 1
    assert clock.begin_tick(10.01, first=False) == 1
    assert clock.begin_tick(10.05, first=False) == 4 and clock.missed == 3
    assert clock.periods == pytest.approx([0.01, 0.04])


def test_the_driver_node_refuses_lockstep_naming_the_simulator():
    import rclpy
    from rclpy.parameter import Parameter

    from pantograph_driver.driver_node import ServoDriverNode

    # a context of its own: the process's default one may be another test module's
    context = rclpy.Context()
    context.init()
    try:
        with pytest.raises(ValueError, match="lockstep.*simulator"):
            ServoDriverNode("driver_lockstep_refused", default_backend="quanser", context=context,
                            parameter_overrides=[Parameter("mode", value="lockstep")])
    finally:
        context.try_shutdown()
