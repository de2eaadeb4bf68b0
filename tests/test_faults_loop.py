"""The closed loop after an interruption, in this process.

Deterministic (issue 9; RELIABILITY.md): re-enabling after an e-stop, a restarted observer and a
restarted simulator. The same faults as process kills are in test_faults_kill.py; here the
simulator is in lockstep on one executor with the observer and the controller, the test holding a
joint reference.

Bumpless means: the first voltage the driver applies once control resumes starts from the 0 V it
applied while stopped (|V| <= 0.5 V: the dead-zone compensation adds 0.15 V), and the linkage
stays in the safe set.
"""
from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from pantograph_msgs.msg import JointReference

from test_faults_common import CLI, LOOP_QOS, Rig, params

RATE = 1000.0  # the YAML's rate
BUMPLESS = 0.5  # [V] (0 V + the controller's 0.15 V dead-zone compensation and one step)
TARGET = [0.25, -0.1]  # [rad] a joint reference inside the safe set


def make_simulator(**overrides):
    from pantograph_sim.simulator_node import SimulatorNode

    return SimulatorNode(cli_args=CLI, parameter_overrides=params(
        mode="lockstep", auto_enable=True, lockstep_timeout=0.02, lockstep_retries=0, **overrides))


def make_observer():
    from pantograph_control.observer_node import ObserverNode

    return ObserverNode(cli_args=CLI, parameter_overrides=params(use_sim_time=True))


def make_controller():
    from pantograph_control.controller_node import ControllerNode

    return ControllerNode(cli_args=CLI, parameter_overrides=params(use_sim_time=True))


class Loop:
    def __init__(self) -> None:
        self.rig = Rig()
        self.states: list[JointState] = []
        self.rig.probe.create_subscription(JointState, "joint_states", self.states.append,
                                           LOOP_QOS)
        self.ref_pub = self.rig.probe.create_publisher(JointReference, "reference/joints",
                                                       LOOP_QOS)
        self.observer = self.rig.add("observer", make_observer())
        self.controller = self.rig.add("controller", make_controller())
        self.sim = self.rig.add("sim", make_simulator())

    def hold(self, position) -> None:
        self.ref_pub.publish(JointReference(position=list(position)))

    def ticks(self, n: int) -> list[JointState]:
        start = len(self.states)
        self.rig.spin_until(lambda: len(self.states) >= start + n, 30.0, f"{n} ticks")
        return self.states[start:]

    def settle(self) -> None:
        self.rig.spin_until(lambda: self.controller.counters["commands"] > 10, 10.0, "the loop")
        self.hold(TARGET)
        self.ticks(800)
        assert np.allclose(self.states[-1].position, TARGET,
                           atol=0.01), "the loop does not reach the reference"
        assert self.sim.safety.state.name == "ENABLED"

    def close(self) -> None:
        self.rig.close()


@pytest.fixture
def loop(rclpy_context):
    lp = Loop()
    lp.settle()
    yield lp
    lp.close()


def first_powered(states: list[JointState]) -> list[float]:
    for s in states:
        if any(v != 0.0 for v in s.effort):
            return list(s.effort)
    raise AssertionError("no voltage applied after the resume")


def test_re_enabling_after_an_estop_is_bumpless(loop):
    """While the driver is e-stopped the controller goes on computing.

    Its integral action must not wind up against the 0 V actually applied, or re-enabling jumps.
    """
    assert loop.rig.call(Trigger, "driver/estop", Trigger.Request()).success
    loop.hold([0.3, -0.05])  # the reference moves on while stopped
    loop.ticks(1000)  # 1 s e-stopped
    assert loop.rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
    assert loop.rig.call(SetBool, "driver/enable", SetBool.Request(data=True)).success
    after = loop.ticks(500)
    volts = first_powered(after)
    assert max(abs(v) for v in volts) <= BUMPLESS, f"first voltage after re-enabling: {volts} V"
    assert loop.sim.safety.state.name == "ENABLED", loop.sim.safety.reason


def test_a_restarted_observer_resumes_bumpless(loop):
    loop.rig.remove("observer")
    loop.hold([0.3, -0.05])
    stopped = loop.ticks(100)  # the driver ticks every 20 ms without commands: its watchdog trips
    assert list(stopped[-1].effort) == [0.0, 0.0]
    start = len(loop.states)
    loop.observer = loop.rig.add("observer", make_observer())
    # 500 ticks with the loop closed again: until the new observer has matched the driver, the
    # lockstep driver ticks on without commands (how long that takes depends on the machine's load)
    loop.rig.spin_until(lambda: loop.observer.counters["updates"] >= 500, 30.0,
                        "500 ticks of the restarted observer")
    after = loop.states[start:]
    volts = first_powered(after)
    assert max(abs(v) for v in volts) <= BUMPLESS, (
        f"first voltage after the observer's restart: {volts} V")
    assert loop.sim.safety.state.name == "ENABLED", loop.sim.safety.reason
    assert np.allclose(after[-1].position, [0.3, -0.05], atol=0.02)


def test_a_restarted_simulator_is_answered_and_resumes_bumpless(loop):
    """A new simulator (a new plant at home, its lockstep time from 0 again).

    The observer and the controller must not drop its stamps as older than the old simulator's.
    """
    loop.rig.remove("sim")
    loop.rig.spin_for(0.1)
    start = len(loop.states)  # from the new simulator's first tick on (the ramp starts there)
    loop.sim = loop.rig.add("sim", make_simulator())
    loop.rig.spin_for(0.5)
    assert loop.controller.counters["commands"] > 0
    commands = loop.controller.counters["commands"]
    loop.ticks(100)
    assert loop.controller.counters["commands"] > commands + 50, (
        f"the controller does not answer the restarted simulator: {loop.controller.counters}, "
        f"observer {loop.observer.counters}")
    volts = first_powered(loop.states[start:])
    assert max(abs(v) for v in volts) <= BUMPLESS, (
        f"first voltage after the simulator's restart: {volts} V")
    assert loop.sim.safety.state.name == "ENABLED", loop.sim.safety.reason
