"""Bad input to the servo driver (simulator).

cmd_voltage values and stamps, the command watchdog on a steady clock, driver/enable, sim/reset and
sim/set_disturbance (issue 9; RELIABILITY.md).

The simulator runs in lockstep in this process and the test plays the controller: it answers
every ``joint_states`` with a ``cmd_voltage`` stamped like it, so the driver ticks once per answer
and a bad message injected between two ticks shows exactly which tick it affected. The plant's
dead zone is 5 V and the driver's voltage limit 4 V, so the linkage never moves: every
``joint_states`` effort is the voltage the safety layer let through, nothing else.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from pantograph_msgs.msg import VoltageCommand
from pantograph_msgs.srv import ResetSimulation, SetDisturbance

from test_faults_common import (CLI, LOOP_QOS, FakeController, Rig, params, refusal_total,
                                stamp_msg, truncated_cdr)

RATE = 250.0
PERIOD_NS = int(1e9 / RATE)
WATCHDOG = 20
LIMIT = 4.0  # the driver's voltage_limit here [V] (below the plant's 5 V dead zone)


def make_simulator(rig: Rig, **overrides):
    from pantograph_sim.simulator_node import SimulatorNode

    # lockstep: a tick nobody answered is published again every 50 ms and never advanced without
    # a command (retries without end); the tests advance time without commands with sim.tick()
    values = dict(rate=RATE, mode="lockstep", auto_enable=True, lockstep_timeout=0.05,
                  lockstep_retries=10000,
                  voltage_limit=LIMIT, watchdog_periods=WATCHDOG, **{"sim.dead_zone": [5.0, 5.0]})
    values.update(overrides)
    return rig.add("sim", SimulatorNode(cli_args=CLI, parameter_overrides=params(**values)))


@pytest.fixture
def loop(rclpy_context):
    rig = Rig()
    ctl = FakeController(rig)
    sim = make_simulator(rig)
    ctl.ticks(5)
    yield rig, sim, ctl
    rig.close()


def efforts(states: list[JointState]) -> np.ndarray:
    return np.array([list(s.effort) for s in states])


def counters(rig: Rig) -> dict[str, int]:
    values, _, _ = rig.diagnostics("sim")
    return {k: int(v) for k, v in values.items() if v.lstrip("-").isdigit()}


# ------------------------------------------------------------------------------ cmd_voltage values
def test_nonfinite_commands_are_rejected_counted_and_the_held_command_stays(loop):
    rig, sim, ctl = loop
    assert efforts(ctl.ticks(5)).tolist() == [[2.0, -2.0]] * 5
    bad_values = ([math.nan, 0.0], [0.0, math.inf], [-math.inf, 1.0], [math.nan, math.nan])
    for bad in bad_values:
        ctl.voltage = bad  # the answer of the next ticks: rejected, the driver holds [2, -2]
        assert efforts(ctl.ticks(3)).tolist() == [[2.0, -2.0]] * 3, bad
        ctl.voltage = [2.0, -2.0]
        ctl.ticks(2)
    c = counters(rig)
    assert c["rejected_nonfinite"] == 3 * len(bad_values)
    assert c["watchdog_trips"] == 0
    values, _, _ = rig.diagnostics("sim")
    assert "non-finite" in values["last_rejection"]


def test_huge_command_is_clamped_to_the_voltage_limit_and_counted(loop):
    rig, sim, ctl = loop
    ctl.voltage = [1e300, -1e300]
    applied = efforts(ctl.ticks(4))
    assert applied[-1].tolist() == [LIMIT, -LIMIT]
    assert np.all(np.abs(applied) <= LIMIT)
    assert counters(rig)["clamped"] >= 3


def test_wrongly_sized_commands_never_reach_the_driver(loop):
    """A VoltageCommand has ``float64[2] voltage``.

    With field checks (``check_fields=True`` or ROS_PYTHON_CHECK_FIELDS=1) rclpy refuses another
    size at the publisher; a truncated CDR message on the wire is discarded by the middleware; the
    driver holds its command.
    """
    rig, sim, ctl = loop
    for size in (1, 3, 0):
        with pytest.raises(AssertionError, match="voltage"):
            VoltageCommand(check_fields=True, voltage=[1.0] * size)
    before = counters(rig)
    torn = VoltageCommand(voltage=[3.0, 3.0])
    torn.header.stamp = ctl.last.header.stamp
    ctl.pub.publish(truncated_cdr(torn, 20))
    rig.spin_for(0.2)
    assert efforts(ctl.ticks(5)).tolist() == [[2.0, -2.0]] * 5
    after = counters(rig)
    assert after["accepted"] > before["accepted"]
    assert all(after[k] == before[k] for k in after if k.startswith("rejected_"))


# ------------------------------------------------------------------------------ cmd_voltage stamps
def test_stale_far_and_out_of_order_stamps_are_rejected_counted_and_change_nothing(loop):
    rig, sim, ctl = loop
    ctl.ticks(30)  # 0.14 s of simulated time
    now_ns = sim.tick_count * PERIOD_NS - PERIOD_NS  # stamp of the newest joint_states
    held = now_ns - PERIOD_NS  # the command in force answers the previous tick
    cases = {
        "rejected_stale": [now_ns - int(0.1e9), 1],  # 100 ms old; 1 ns after the epoch
        "rejected_future": [2 ** 31 * 10 ** 9 - 1, now_ns + int(1e9)],
        "rejected_out_of_order": [held - 1],
    }
    ctl.answer = False
    rig.spin_for(0.1)  # the answer in flight
    before = counters(rig)
    for stamps in cases.values():
        for stamp in stamps:
            ctl.send([3.0, 3.0], stamp_msg(stamp))
    rig.spin_for(0.2)
    after = counters(rig)
    for counter, stamps in cases.items():
        assert after[counter] - before[counter] == len(stamps), counter
    assert after["accepted"] == before["accepted"]
    ctl.answer = True
    ctl.send(ctl.voltage, ctl.last.header.stamp)
    assert efforts(ctl.ticks(3)).tolist() == [[2.0, -2.0]] * 3


def test_a_negative_stamp_is_rejected_and_the_driver_survives(loop):
    """builtin_interfaces/Time.sec is an int32.

    A stamp before 1970 is valid on the wire (and rclpy's Time.from_msg raises ValueError for it).
    """
    rig, sim, ctl = loop
    ctl.answer = False
    before = counters(rig)
    command = VoltageCommand(voltage=[3.0, 3.0])
    command.header.stamp.sec = -1
    ctl.pub.publish(command)
    try:
        rig.spin_for(0.2)
    except Exception as exc:  # noqa: BLE001 - the failure under test
        pytest.fail(f"a cmd_voltage stamped sec=-1 raised out of the driver's callback: {exc!r}")
    after = counters(rig)
    assert sum(after[k] - before[k] for k in after if k.startswith("rejected_")) == 1
    ctl.answer = True
    ctl.send(ctl.voltage, ctl.last.header.stamp)
    assert efforts(ctl.ticks(3)).tolist() == [[2.0, -2.0]] * 3


def test_a_command_stamped_after_the_newest_tick_is_rejected(loop):
    """A command answers a joint_states that exists.

    One stamped 30 ms after the newest tick (inside max_command_age) cannot, and must neither act
    nor block the genuine commands.
    """
    rig, sim, ctl = loop
    ctl.ticks(10)
    before = counters(rig)
    ctl.answer = False
    future = VoltageCommand(voltage=[3.5, 3.5])
    future.header.stamp = stamp_msg((sim.tick_count - 1) * PERIOD_NS + int(0.03e9))
    ctl.pub.publish(future)
    rig.spin_for(0.1)
    ctl.answer = True
    ctl.send(ctl.voltage, ctl.last.header.stamp)
    applied = efforts(ctl.ticks(30))
    after = counters(rig)
    assert after["rejected_future"] - before["rejected_future"] == 1, (
        "the future command was accepted")
    assert after["rejected_out_of_order"] == before["rejected_out_of_order"]
    assert after["watchdog_trips"] == before["watchdog_trips"]
    assert applied.tolist() == [[2.0, -2.0]] * 30


# ------------------------------------------------------------------------------ watchdog
def test_watchdog_gives_0V_at_the_21st_tick_without_a_command_and_does_not_latch(loop):
    rig, sim, ctl = loop
    ctl.answer = False
    rig.spin_for(0.2)  # the answer in flight ticks once more; then nobody answers
    ticks = []
    for _ in range(WATCHDOG + 5):
        sim.tick()  # the timer's own call: time passes without a command
        ticks.append(list(ctl.ticks(1)[0].effort))
    assert ticks[:WATCHDOG - 1] == [[2.0, -2.0]] * (WATCHDOG - 1)
    assert ticks[WATCHDOG:] == [[0.0, 0.0]] * 5
    assert counters(rig)["watchdog_trips"] == 1
    ctl.answer = True
    ctl.send(ctl.voltage, ctl.last.header.stamp)
    assert efforts(ctl.ticks(3))[-1].tolist() == [2.0, -2.0]


class JumpingClock:
    """/clock for a realtime driver with use_sim_time.

    ROS time = steady time + ``offset``, so a change of ``offset`` is a step of the system clock
    while the driver's timer runs on.
    """

    def __init__(self, rig: Rig) -> None:
        import time

        self.rig = rig
        self.pub = rig.probe.create_publisher(ClockMsg, "/clock", LOOP_QOS)
        self.base = 1_700_000_000 * 10 ** 9 - time.monotonic_ns()
        self.offset = 0
        self.timer = rig.probe.create_timer(0.001, self.publish)

    def publish(self) -> None:
        import time

        self.pub.publish(ClockMsg(clock=stamp_msg(self.base + self.offset + time.monotonic_ns())))


@pytest.mark.parametrize("jump_s", [1e6, -1e6], ids=["forward", "backward"])
def test_watchdog_runs_on_the_steady_clock_when_ros_time_jumps(rclpy_context, jump_s):
    """Realtime driver at 250 Hz whose ROS time jumps by +-1e6 s keeps ticking.

    Its ROS time is ``use_sim_time``, /clock from the test. It takes the commands
    answering its new stamps (control resumes), and its watchdog still brings 0 V after 20 ticks
    without a command.
    """
    rig = Rig()
    try:
        clock = JumpingClock(rig)
        rig.spin_for(0.1)
        ctl = FakeController(rig)
        sim = make_simulator(rig, mode="realtime", use_sim_time=True)
        ctl.ticks(50)
        assert efforts(ctl.states[-10:]).tolist() == [[2.0, -2.0]] * 10
        clock.offset = int(jump_s * 1e9)
        ctl.ticks(100)
        assert efforts(ctl.states[-20:]).tolist() == [[2.0, -2.0]] * 20, (
            f"control did not resume after the jump: {sim.safety.last_rejection}")
        assert abs(ctl.last.header.stamp.sec - (clock.base + clock.offset) / 1e9) < 1e5
        ctl.answer = False
        silent = ctl.ticks(WATCHDOG + 10)
        assert efforts(silent[WATCHDOG + 2:]).tolist() == [[0.0, 0.0]] * 8, "no 0 V after the jump"
        ctl.answer = True
        ctl.ticks(30)
        assert efforts(ctl.states[-10:]).tolist() == [[2.0, -2.0]] * 10
    finally:
        rig.close()


# ------------------------------------------------------------------------------ driver/enable
def test_enable_is_refused_while_latched_counted_and_the_latch_stays(loop):
    rig, sim, ctl = loop
    reply = rig.call(Trigger, "driver/estop", Trigger.Request())
    assert reply.success
    before = counters(rig)
    reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
    assert not reply.success and "ESTOPPED" in reply.message and "latched" in reply.message
    assert efforts(ctl.ticks(5)).tolist() == [[0.0, 0.0]] * 5
    after = counters(rig)
    assert after["enable_refused"] == before["enable_refused"] + 1
    assert after["rejected_not_enabled"] >= before["rejected_not_enabled"] + 5
    _, level, message = rig.diagnostics("sim")
    assert message.startswith("ESTOPPED") and level == 1  # DiagnosticStatus.WARN
    assert rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
    assert rig.call(SetBool, "driver/enable", SetBool.Request(data=True)).success
    ctl.send(ctl.voltage, ctl.last.header.stamp)
    assert efforts(ctl.ticks(3))[-1].tolist() == [2.0, -2.0]


# ------------------------------------------------------------------------------ sim services
def test_sim_reset_with_nonfinite_angles_is_refused_and_changes_nothing(loop):
    rig, sim, ctl = loop
    pose = sim.backend.plant.position.copy()
    for position in ([math.nan, 0.0], [0.0, math.inf], [-math.inf, math.nan]):
        reply = rig.call(ResetSimulation, "sim/reset", ResetSimulation.Request(position=position))
        assert not reply.success and "position" in reply.message, position
        assert sim.safety.state.name == "ENABLED"
        assert np.array_equal(sim.backend.plant.position, pose)
        assert efforts(ctl.ticks(3)).tolist() == [[2.0, -2.0]] * 3


def test_sim_reset_to_a_huge_angle_is_refused(loop):
    rig, sim, ctl = loop
    pose = sim.backend.plant.position.copy()
    reply = rig.call(ResetSimulation, "sim/reset", ResetSimulation.Request(position=[1e300, 0.0]))
    assert not reply.success, f"sim/reset accepted 1e300 rad: {reply.message}"
    assert np.array_equal(sim.backend.plant.position, pose)
    assert sim.safety.state.name == "ENABLED"


BAD_DISTURBANCES = {
    "nan step": ("input_step", [math.nan, 0.0]),
    "inf noise": ("noise_std", [math.inf, math.inf]),
    "negative frequency": ("output_sine_frequency", [-1.0, 0.0]),
    "negative noise": ("noise_std", [-0.1, -0.1]),
    "unequal noise": ("noise_std", [0.01, 0.02]),
}
HUGE_DISTURBANCES = {
    "huge step": ("input_step", [1e300, 0.0]),
    "huge noise": ("noise_std", [1e300, 1e300]),
    "huge sine": ("output_sine_amplitude", [1e300, 0.0]),
}


def disturbance_request(field: str, value) -> SetDisturbance.Request:
    request = SetDisturbance.Request()
    setattr(request, field, value)
    if field == "output_sine_amplitude":
        request.output_sine_frequency = [10.0, 0.0]
    return request


def assert_refused_and_nothing_changed(rig, sim, ctl, cases: dict) -> None:
    for case, (field, value) in cases.items():
        reply = rig.call(SetDisturbance, "sim/set_disturbance", disturbance_request(field, value))
        assert not reply.success, f"{case} accepted: {reply.message}"
        assert field in reply.message, case
        states = ctl.ticks(10)
        assert efforts(states).tolist() == [[2.0, -2.0]] * 10, case
        assert [list(s.position) for s in states] == [[0.0, 0.0]] * 10, case
        assert sim.safety.state.name == "ENABLED", case


def test_sim_set_disturbance_bad_values_are_refused_and_change_nothing(loop):
    assert_refused_and_nothing_changed(*loop, BAD_DISTURBANCES)


def test_sim_set_disturbance_huge_values_are_refused(loop):
    assert_refused_and_nothing_changed(*loop, HUGE_DISTURBANCES)


def test_refused_sim_requests_are_counted_on_diagnostics(loop):
    rig, sim, ctl = loop
    before = refusal_total(rig.diagnostics("sim")[0])
    assert not rig.call(ResetSimulation, "sim/reset",
                        ResetSimulation.Request(position=[math.nan, 0.0])).success
    assert not rig.call(SetDisturbance, "sim/set_disturbance",
                        disturbance_request("input_step", [math.nan, 0.0])).success
    after = refusal_total(rig.diagnostics("sim")[0])
    assert after == before + 2, (
        "refused sim/reset and sim/set_disturbance requests are not counted on /diagnostics")
