"""Timing faults injected by the lockstep simulator (``timing_faults.*``, issue 14 item 2).

Over topics.

- The applied voltage (joint_states ``effort``) is, tick by tick, what the fault model says: a
  probe answers each joint_states with a command that encodes the tick it answers, so a latency of
  L shows as the effort of tick m being the command answering tick m - 1 - L, and lost or late
  commands leave the older command held.
- Two closed-loop runs (simulator, observer, controller) with the same faults and seed give
  bit-identical joint_states.
- The injected faults are counted on /diagnostics; the parameters are refused in real time and on
  the hardware driver.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import VoltageCommand
from pantograph_driver.driver_node import ServoDriverNode
from pantograph_sim.timing_faults import TimingFaultConfig, TimingFaults
from pantograph_common.node_support import DEFAULT_QOS, LOOP_QOS, make_executor
from pantograph_sim.simulator_node import SimulatorNode
from ros_testing import lockstep_step_response, wait_for

RATE = 1000.0


def P(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def faults(**kw) -> dict:
    return {f"timing_faults.{k}": v for k, v in kw.items()}


def encoded(k: int) -> float:
    """Return the probe's command answering tick k [V]: below the dead zone (the linkage stays)."""
    return 0.001 * (1 + k % 200)


def run_probe(test_node, ticks: int, **fault_params) -> tuple[np.ndarray, SimulatorNode, dict]:
    """Run the simulator in lockstep answered by the probe for ``ticks`` ticks.

    (effort[0] per tick, the simulator, the last /diagnostics key/values of the simulator).
    """
    efforts: dict[int, float] = {}
    diagnostics: dict = {}
    cmd_pub = test_node.create_publisher(VoltageCommand, "cmd_voltage", LOOP_QOS)

    def on_joint_states(msg: JointState) -> None:
        k = round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) * RATE)
        efforts[k] = msg.effort[0]
        cmd = VoltageCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.voltage = [encoded(k), 0.0]
        cmd_pub.publish(cmd)

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "servo driver" in status.name:
                diagnostics.update({kv.key: kv.value for kv in status.values})

    subs = [test_node.create_subscription(JointState, "joint_states", on_joint_states, LOOP_QOS),
            test_node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics,
                                          DEFAULT_QOS)]
    executor = make_executor("events")
    executor.add_node(test_node)
    sim = SimulatorNode(parameter_overrides=P(rate=RATE, mode="lockstep", auto_enable=True,
                                              lockstep_timeout=0.05,
                                              lockstep_retries=1000, **faults(**fault_params)))
    executor.add_node(sim)
    try:
        wait_for(lambda: sim.tick_count >= ticks + 2, 120.0, f"{ticks} lockstep ticks",
                 spin=lambda: executor.spin_once(timeout_sec=0.05))
        assert sim.missed_ticks == 0, (
            "a tick advanced without its command: the run is not lockstep")
        sim.publish_diagnostics()
        wait_for(lambda: "ticks" in diagnostics, 10.0, "the simulator's /diagnostics",
                 spin=lambda: executor.spin_once(timeout_sec=0.05))
    finally:
        executor.remove_node(sim)
        executor.remove_node(test_node)
        executor.shutdown()
        for sub in subs:
            test_node.destroy_subscription(sub)
        test_node.destroy_publisher(cmd_pub)
        sim.on_shutdown()
        sim.destroy_node()
    return np.array([efforts[k] for k in range(ticks)]), sim, diagnostics


def expected_efforts(config: TimingFaultConfig, ticks: int) -> np.ndarray:
    """Effort per tick from the fault model alone.

    The newest command handed over so far (an older one arriving later is refused as out of order),
    0 V before the first.
    """
    model = TimingFaults(config, 1.0 / RATE)
    held, out = None, []
    for m in range(ticks):
        for k in model.due(m):
            held = k if held is None or k > held else held
        out.append(0.0 if held is None else encoded(held))
        model.submit(m, m)
    return np.array(out)


@pytest.mark.parametrize("latency", [0, 1, 2, 3], ids=lambda L: f"L={L}")
def test_a_latency_of_l_ticks_shows_in_the_applied_voltage_l_ticks_later(test_node, latency):
    ticks = 300
    effort, sim, diagnostics = run_probe(test_node, ticks, latency_ticks=latency)
    m = np.arange(ticks)
    want = np.where(m >= 1 + latency, [encoded(k) for k in m - 1 - latency], 0.0)
    np.testing.assert_allclose(effort, want, atol=1e-12)
    if latency:
        assert int(diagnostics["timing_faults.delayed"]) >= ticks
        assert int(diagnostics["timing_faults.lost"]) == 0
    else:  # no fault configured: the plain path, no fault counters
        assert sim.timing_faults is None


def test_lost_jittered_and_stalled_commands_leave_the_older_command_held(test_node):
    fault_params = dict(latency_ticks=2, loss=0.1, jitter=0.2, jitter_ticks=1, seed=5,
                        stall_start=0.2, stall_ticks=12)
    ticks = 400
    effort, _, diagnostics = run_probe(test_node, ticks, **fault_params)
    np.testing.assert_allclose(effort, expected_efforts(TimingFaultConfig(**fault_params), ticks),
                               atol=1e-12)
    assert int(diagnostics["timing_faults.lost"]) > 20
    assert int(diagnostics["timing_faults.jittered"]) > 40
    assert int(diagnostics["timing_faults.stalled"]) == 12


def closed_loop(test_node, ticks: int, fault_params: dict) -> np.ndarray:
    def faults_acted(sim) -> None:
        assert sim.timing_faults.lost > 0 and sim.timing_faults.jittered > 0

    return lockstep_step_response(test_node, RATE, ticks,
                                  controller=dict(controller="state_feedback_lq",
                                                  observer="kalman"),
                                  observer=dict(observer="kalman"),
                                  simulator=faults(**fault_params), check=faults_acted)


def test_closed_loop_with_faults_is_reproducible_for_a_seed(test_node):
    fault_params = dict(latency_ticks=3, loss=0.05, jitter=0.10, jitter_ticks=1, seed=14)
    first = closed_loop(test_node, 800, fault_params)
    second = closed_loop(test_node, 800, fault_params)
    assert len(first) == len(second) == 800
    assert np.abs(first[:, 2]).max() > math.radians(20.0), (
        "the joints did not move: nothing was compared")
    assert np.array_equal(first, second), "two lockstep runs with the same faults and seed differ"
    other = closed_loop(test_node, 800, {**fault_params, "seed": 15})
    assert not np.array_equal(first,
                              other), "another seed gave the same run: the faults did not act"


def test_timing_faults_are_refused_in_realtime_and_on_the_hardware_driver(rclpy_context):
    with pytest.raises(ValueError, match="timing_faults.*lockstep"):
        SimulatorNode(parameter_overrides=P(mode="realtime", **faults(latency_ticks=1)))
    with pytest.raises(ValueError, match="timing_faults.*lockstep.*quanser"):
        ServoDriverNode("driver", default_backend="quanser",
                        parameter_overrides=P(**faults(loss=0.05)))
    with pytest.raises(ValueError, match="timing_faults.loss must be < 1"):
        SimulatorNode(parameter_overrides=P(mode="lockstep", **faults(loss=1.0)))
