"""Lockstep is deterministic: the same closed loop over topics, run twice, gives identical samples.

Equal seeds give identical plant samples (pantograph_sim tests); here the whole loop (simulator,
observer, controller over real topics) is run twice in lockstep from the same start, and every
joint_states sample must be bit-identical. (Its speed is a benchmark: BENCHMARKS.md, lockstep.)
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import JointReference
from pantograph_control.controller_node import ControllerNode
from pantograph_control.observer_node import ObserverNode
from pantograph_kinematics.node_support import LOOP_QOS, make_executor
from pantograph_sim.simulator_node import SimulatorNode
from ros_testing import wait_for

RATE = 500.0
TICKS = 1000  # 2 s of simulated time


def run_once(test_node) -> np.ndarray:
    P = lambda **kw: [Parameter(k, value=v) for k, v in kw.items()]  # noqa: E731
    controller = ControllerNode(parameter_overrides=P(rate=RATE))
    observer = ObserverNode(parameter_overrides=P(rate=RATE))
    samples: list[tuple] = []
    sub = test_node.create_subscription(JointState, "joint_states",
                                        lambda m: samples.append((m.header.stamp.sec, m.header.stamp.nanosec, *m.position, *m.effort)),
                                        LOOP_QOS)
    pub = test_node.create_publisher(JointReference, "reference/joints", LOOP_QOS)
    executor = make_executor("events")
    for node in (controller, observer, test_node):
        executor.add_node(node)
    # the controller holds its reference before the first tick, so every run starts alike
    wait_for(lambda: pub.get_subscription_count() > 0, 10.0, "controller subscription",
             spin=lambda: executor.spin_once(timeout_sec=0.05))
    pub.publish(JointReference(position=[math.radians(25.0), math.radians(-15.0)]))
    wait_for(lambda: controller._reference is not None, 10.0, "the reference at the controller",
             spin=lambda: executor.spin_once(timeout_sec=0.05))
    sim = SimulatorNode(parameter_overrides=P(rate=RATE, mode="lockstep", auto_enable=True,
                                              lockstep_timeout=0.05, lockstep_retries=1000))
    executor.add_node(sim)
    try:
        wait_for(lambda: sim.tick_count >= TICKS + 5 and len(samples) >= TICKS + 5, 120.0, f"{TICKS} lockstep ticks",
                 spin=lambda: executor.spin_once(timeout_sec=0.05))
        assert sim.missed_ticks == 0, "a tick advanced without its command: the run is not lockstep"
    finally:
        for node in (controller, observer, test_node, sim):
            executor.remove_node(node)
        executor.shutdown()
        test_node.destroy_subscription(sub)
        test_node.destroy_publisher(pub)
        for node in (controller, observer):
            node.destroy_node()
        sim.on_shutdown()
        sim.destroy_node()
    data = np.array(samples, dtype=float)
    # one row per tick (a repeated tick keeps its last message)
    _, last = np.unique((data[::-1, 0] * 1e9 + data[::-1, 1]), return_index=True)
    return data[::-1][last][:TICKS]


def test_lockstep_closed_loop_is_reproducible(test_node):
    first = run_once(test_node)
    second = run_once(test_node)
    assert len(first) == TICKS and len(second) == TICKS
    assert np.abs(first[:, 2]).max() > math.radians(20.0), "the joints did not move: nothing was compared"
    assert np.array_equal(first, second), "two lockstep runs differ"
