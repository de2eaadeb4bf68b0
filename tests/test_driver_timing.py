"""The real-time simulator's clock and the loop-health reports (issue 14, items 2 and 5).

- A late tick of the real-time simulator advances its plant by every period that passed (several
  plant steps under the held voltage, capped), counted as missed ticks: deterministic, with the
  driver's steady clock replaced by the test's.
- When more than 1 % of the ticks of the last second were missed, or more than 1 % of the commands
  were late or rejected, or the command watchdog tripped, the driver's /diagnostics status goes to
  WARN with the figure, it logs a WARN (at most once per second) and an INFO when it recovers; the
  observer and the controller likewise for what they see; bringup prints the WARN statuses.
  Deterministic with the test's clock, and once over topics in real time (a driver the test
  stalls reports WARN with the figure; a healthy one stays OK), without timed assertions.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from test_faults_common import CLI, Rig, params

WARN = DiagnosticStatus.WARN[0] if isinstance(DiagnosticStatus.WARN,
                                              bytes) else DiagnosticStatus.WARN
OK = 0


class SteadyClock:
    """Stands in for the ``time`` module of driver_node: ``monotonic()`` is the test's [s]."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t

    def __getattr__(self, name):
        return getattr(time, name)


class Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, text: str, **_) -> None:
        self.lines.append(("warn", text))

    def info(self, text: str, **_) -> None:
        self.lines.append(("info", text))

    def error(self, text: str, **_) -> None:
        self.lines.append(("error", text))


@pytest.fixture
def clocked(rclpy_context, monkeypatch):
    """Make a real-time SimulatorNode at 100 Hz that is never spun.

    The test ticks it by hand on its own steady clock, and reads the diagnostics it would publish
    and the lines it would log.
    """
    from pantograph_driver import driver_node
    from pantograph_sim.simulator_node import SimulatorNode

    clock = SteadyClock()
    monkeypatch.setattr(driver_node, "time", clock)
    made = []

    def make(**overrides):
        # the slew limit off: the safety layer measures its dt on ROS time, which the test does not
        # move
        values = dict(rate=100.0, mode="realtime", auto_enable=True, watchdog_periods=10000,
                      max_command_age=10.0,
                      slew_rate=1e6)
        values.update(overrides)
        sim = SimulatorNode(node_name=f"timing_sim_{len(made)}", cli_args=CLI,
                            parameter_overrides=params(**values))
        log = Log()
        sim.get_logger = lambda: log
        sim.published = []
        sim.diagnostics_pub.publish = lambda msg: sim.published.append(msg.status[0])
        sim.log = log
        made.append(sim)
        return sim

    yield clock, make
    for sim in made:
        sim.on_shutdown()
        sim.destroy_node()


def count_advances(sim) -> list[int]:
    calls = [0]
    inner = sim.backend.advance

    def advance(dt):
        calls[0] += 1
        inner(dt)

    sim.backend.advance = advance
    return calls


def command(sim, volts) -> None:
    """Submit a command answering the newest tick (as the controller would)."""
    from pantograph_msgs.msg import VoltageCommand
    from builtin_interfaces.msg import Time

    ns = sim._last_stamp_ns
    sim._on_command(VoltageCommand(header=_header(Time(sec=ns // 10**9, nanosec=ns % 10**9)),
                                   voltage=list(volts)))


def _header(stamp):
    from std_msgs.msg import Header

    return Header(stamp=stamp)


# ---------------------------------------------------------------------------------- item 2
def test_a_late_tick_advances_the_plant_by_every_elapsed_period_counted_as_missed(clocked):
    clock, make = clocked
    sim = make()
    calls = count_advances(sim)
    sim.tick()  # tick 0: no advance
    assert calls[0] == 0
    clock.t += 0.010
    sim.tick()
    assert calls[0] == 1 and sim.missed_ticks == 0
    clock.t += 0.050  # five periods since the last tick
    sim.tick()
    assert calls[0] == 6 and sim.missed_ticks == 4
    clock.t += 0.0104  # on time again (jitter below half a period)
    sim.tick()
    assert calls[0] == 7 and sim.missed_ticks == 4


def test_the_catch_up_is_capped_and_the_time_beyond_is_counted_as_lost(clocked):
    clock, make = clocked
    sim = make(max_catch_up_periods=40)
    calls = count_advances(sim)
    sim.tick()
    clock.t += 1.0  # a 1 s stall: 100 periods, of which 40 are simulated
    sim.tick()
    assert calls[0] == 40
    assert sim.missed_ticks == 99
    assert sim.plant_time_lost == pytest.approx(0.60, abs=1e-9)
    clock.t += 0.010  # and the next tick is one period again (the clock re-anchored)
    sim.tick()
    assert calls[0] == 41 and sim.missed_ticks == 99


def test_late_ticks_leave_the_plant_where_on_time_ticks_leave_it(clocked):
    """Late ticks move the plant exactly as on-time ticks do.

    Under the same held voltage, 2 ticks 50 ms apart move the plant exactly as 10 ticks 10 ms
    apart: the motors keep moving between late ticks (before, the late plant lagged behind).
    """
    clock, make = clocked
    on_time, late = make(), make()
    for sim in (on_time, late):
        sim.tick()
        command(sim, [1.5, 1.5])
    clock.t += 0.010
    for sim in (on_time, late):
        sim.tick()  # applies the command: from here on the held voltage is 1.5 V
    start = on_time.backend.read_positions().copy()
    for _ in range(10):
        clock.t += 0.010
        on_time.tick()
    clock.t -= 0.100
    for _ in range(2):
        clock.t += 0.050
        late.tick()
    moved = on_time.backend.read_positions()
    assert np.all(np.abs(moved - start) > 1e-3)  # it moved: the comparison means something
    np.testing.assert_array_equal(late.backend.read_positions(), moved)
    assert late.missed_ticks == 8 and on_time.missed_ticks == 0


# ---------------------------------------------------------------------------------- item 5,
# deterministic
def run_ticks(clock, sim, seconds: float, spacing: float, answer: bool = False,
              late_every: int = 0) -> None:
    """Tick ``sim`` every ``spacing`` s for ``seconds``.

    With ``answer`` a command after each tick, and every ``late_every``-th one only after the next
    tick (late).
    """
    n = round(seconds / spacing)
    pending = None
    for k in range(n):
        clock.t += spacing
        sim.tick()
        if pending is not None:
            sim._on_command(pending)
            pending = None
        if answer:
            from pantograph_msgs.msg import VoltageCommand
            from builtin_interfaces.msg import Time

            ns = sim._last_stamp_ns
            msg = VoltageCommand(header=_header(Time(sec=ns // 10**9, nanosec=ns % 10**9)),
                                 voltage=[0.0, 0.0])
            if late_every and k % late_every == 0:
                pending = msg
            else:
                sim._on_command(msg)


def test_missed_ticks_above_one_percent_give_warn_with_the_figure_then_ok_again(clocked):
    clock, make = clocked
    sim = make()
    sim.tick()
    run_ticks(clock, sim, 1.0, 0.010)
    sim.publish_diagnostics()
    assert sim.published[-1].level[0] == OK, sim.published[-1].message
    run_ticks(clock, sim, 1.0, 0.030)  # each tick three periods late: two of three missed
    sim.publish_diagnostics()
    status = sim.published[-1]
    assert status.level[0] == WARN
    assert "missed 67 % of 99 ticks in the last 1.0 s (period p99 30.0 ms)" in status.message
    assert sim.log.lines[-1][0] == "warn" and "missed 67 %" in sim.log.lines[-1][1]
    warned = len(sim.log.lines)
    run_ticks(clock, sim, 0.5, 0.030)
    sim.publish_diagnostics()  # half a second later, still bad: WARN, but no second log line yet
    assert sim.published[-1].level[0] == WARN and len(sim.log.lines) == warned
    run_ticks(clock, sim, 0.5, 0.030)
    sim.publish_diagnostics()
    assert len(sim.log.lines) == warned + 1 and sim.log.lines[-1][0] == "warn"
    run_ticks(clock, sim, 1.0, 0.010)
    sim.publish_diagnostics()
    assert sim.published[-1].level[0] == OK, sim.published[-1].message
    assert sim.log.lines[-1][0] == "info" and "holds its rate again" in sim.log.lines[-1][1]


def test_one_missed_tick_in_a_second_stays_ok(clocked):
    clock, make = clocked
    sim = make()
    sim.tick()
    sim.publish_diagnostics()
    run_ticks(clock, sim, 0.5, 0.010)
    run_ticks(clock, sim, 0.020, 0.020)  # one tick late by a period: 1 % of 100
    run_ticks(clock, sim, 0.48, 0.010)
    sim.publish_diagnostics()
    assert sim.missed_ticks == 1
    assert sim.published[-1].level[0] == OK, sim.published[-1].message
    assert sim.log.lines == []


def assert_warns(sim, text: str) -> None:
    """Publish the diagnostics: the driver's status is WARN and says ``text``."""
    sim.publish_diagnostics()
    status = sim.published[-1]
    assert status.level[0] == WARN
    assert text in status.message


def test_late_commands_above_one_percent_give_warn(clocked):
    clock, make = clocked
    sim = make()
    sim.tick()
    run_ticks(clock, sim, 1.0, 0.010, answer=True)
    sim.publish_diagnostics()
    assert sim.published[-1].level[0] == OK, sim.published[-1].message
    # 10 % arrive after the next tick
    run_ticks(clock, sim, 1.0, 0.010, answer=True, late_every=10)
    assert_warns(sim, "late or rejected 10 % of 100 commands in the last 1.0 s")


def test_a_watchdog_trip_gives_warn(clocked):
    clock, make = clocked
    sim = make(watchdog_periods=5)
    sim.tick()
    run_ticks(clock, sim, 0.5, 0.010, answer=True)
    sim.publish_diagnostics()
    run_ticks(clock, sim, 0.5, 0.010)  # the controller went quiet
    assert_warns(sim, "command watchdog tripped 1 time in the last")


def test_lockstep_judges_commands_but_not_the_wall_clock(clocked):
    clock, make = clocked
    sim = make(mode="lockstep", lockstep_timeout=10.0)
    sim.publish_diagnostics()
    for _ in range(50):
        clock.t += 0.5  # the wall clock means nothing in lockstep
        command(sim, [0.0, 0.0])  # answering the newest tick makes the next one run
    sim.publish_diagnostics()
    assert sim.tick_count == 51 and sim.missed_ticks == 0
    assert sim.published[-1].level[0] == OK, sim.published[-1].message


# ---------------------------------------------------------------------------------- bringup prints
def test_bringup_prints_warn_statuses_throttled_per_node_and_the_recovery():
    from pantograph_control.bringup import DiagnosticsPrinter

    lines: list[str] = []
    printer = DiagnosticsPrinter(out=lines.append)
    assert printer.on_status("/pantograph/observer: observer", 0, "kalman", 0.0) is None
    printer.on_status("/pantograph/simulator: servo driver (sim)", 1,
                      "ENABLED: enabled; missed 27 % of 1000 ticks", 0.0)
    printer.on_status("/pantograph/simulator: servo driver (sim)", 1,
                      "ENABLED: enabled; missed 30 % of 1000 ticks", 1.0)
    printer.on_status("/pantograph/controller: controller", 1,
                      "restarted from 0 V 5 % of 1000 commands", 1.0)
    printer.on_status("/pantograph/simulator: servo driver (sim)", 2, "FAULT: backend error", 2.0)
    printer.on_status("/pantograph/simulator: servo driver (sim)", 0, "DISABLED: acknowledged",
                      3.0)
    printer.on_status("/pantograph/simulator: servo driver (sim)", 0, "DISABLED: acknowledged",
                      4.0)
    assert lines == [
        "bringup: WARN: /pantograph/simulator: servo driver (sim): ENABLED: enabled; missed 27 % "
        "of 1000 ticks",
        "bringup: WARN: /pantograph/controller: controller: restarted from 0 V 5 % of 1000 "
        "commands",
        "bringup: ERROR: /pantograph/simulator: servo driver (sim): FAULT: backend error",
        "bringup: OK again: /pantograph/simulator: servo driver (sim): DISABLED: acknowledged",
    ]
    printer.on_status("/pantograph/controller: controller", 1, "still", 1.0 + printer.interval)
    assert lines[-1] == "bringup: WARN: /pantograph/controller: controller: still"


# ---------------------------------------------------------------------------------- over topics,
# real time
def driver_statuses(rig: Rig, node_name: str) -> list[DiagnosticStatus]:
    return [s for s in rig.all_statuses if s.name.startswith(f"/pantograph/{node_name}:")]


@pytest.fixture
def rig(rclpy_context):
    rig = Rig()
    rig.all_statuses = []
    rig.probe.create_subscription(DiagnosticArray, "/diagnostics",
                                  lambda m: rig.all_statuses.extend(m.status), 10)
    yield rig
    rig.close()


def test_a_stalled_real_time_driver_reports_warn_with_the_figure(rig):
    from pantograph_sim.simulator_node import SimulatorNode

    rig.add("sim", SimulatorNode(node_name="stalled_sim", cli_args=CLI, parameter_overrides=params(
        rate=200.0, mode="realtime", auto_enable=False)))
    deadline = time.monotonic() + 60.0
    warned = []
    while not warned and time.monotonic() < deadline:
        spin_end = time.monotonic() + 0.02
        while time.monotonic() < spin_end:
            rig.spin_once(0.005)
        time.sleep(0.03)  # the test holds the executor: ticks are due but not run
        warned = [s for s in driver_statuses(rig, "stalled_sim") if s.level[0] == WARN]
    assert warned, [s.message for s in driver_statuses(rig, "stalled_sim")]
    message = warned[0].message
    assert "missed" in message and "% of" in message
    assert "ticks in the last" in message and "period p99" in message
    values = {kv.key: kv.value for kv in warned[0].values}
    assert int(values["missed_ticks"]) > 0


def test_a_healthy_real_time_driver_stays_ok(rig):
    from pantograph_sim.simulator_node import SimulatorNode

    rig.add("sim", SimulatorNode(node_name="healthy_sim", cli_args=CLI, parameter_overrides=params(
        rate=20.0, mode="realtime", auto_enable=False)))
    deadline = time.monotonic() + 60.0
    while len(driver_statuses(rig, "healthy_sim")) < 3 and time.monotonic() < deadline:
        rig.spin_once(0.01)
    statuses = driver_statuses(rig, "healthy_sim")
    assert len(statuses) >= 3
    # 20 Hz: a tick would have to come 75 ms late to count as missed
    assert all(s.level[0] == OK for s in statuses), [s.message for s in statuses]


# ---------------------------------------------------------------------------------- observer,
# controller
def stamp_of(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def capture(node, monkeypatch, module) -> tuple[SteadyClock, Log]:
    clock = SteadyClock()
    monkeypatch.setattr(module, "time", clock)
    log = Log()
    node.get_logger = lambda: log
    node.published = []
    node.diagnostics_pub.publish = lambda msg: node.published.append(msg.status[0])
    return clock, log


def test_the_observer_warns_about_missing_joint_states_with_the_figure(rclpy_context, monkeypatch):
    from sensor_msgs.msg import JointState

    from pantograph_control import observer_node

    node = observer_node.ObserverNode(node_name="timing_observer", cli_args=CLI,
                                      parameter_overrides=params(rate=100.0, observer="kalman"))
    try:
        clock, log = capture(node, monkeypatch, observer_node)
        ns = [10**9]

        def feed(seconds: float, spacing: float) -> None:
            for _ in range(round(seconds / spacing)):
                ns[0] += round(spacing * 1e9)
                clock.t += spacing
                node._on_joint_states(JointState(header=_header(stamp_of(ns[0])), position=[0.0,
                                                                                            0.0],
                                                 effort=[0.0, 0.0]))

        feed(0.1, 0.010)
        node._publish_diagnostics()
        feed(1.0, 0.010)
        node._publish_diagnostics()
        assert node.published[-1].level[0] == OK, node.published[-1].message
        feed(1.0, 0.030)  # the driver misses two ticks of three
        node._publish_diagnostics()
        status = node.published[-1]
        assert status.level[0] == WARN
        assert "missing 67 % of 99 joint_states in the last 1.0 s" in status.message
        assert log.lines[-1][0] == "warn" and "missing 67 %" in log.lines[-1][1]
        feed(1.0, 0.010)
        node._publish_diagnostics()
        assert node.published[-1].level[0] == OK and log.lines[-1][0] == "info"
    finally:
        node.destroy_node()


def test_the_controller_warns_when_its_commands_are_not_applied(rclpy_context, monkeypatch):
    from pantograph_msgs.msg import JointReference, StateEstimate

    from pantograph_control import controller_node

    node = controller_node.ControllerNode(node_name="timing_controller", cli_args=CLI,
                                          parameter_overrides=params(
        rate=100.0, controller="pv", observer="derivative"))
    try:
        clock, log = capture(node, monkeypatch, controller_node)
        node._on_reference(JointReference(position=[0.3, 0.3], velocity=[0.0, 0.0],
                                          acceleration=[0.0, 0.0]))
        ns = [10**9]

        def feed(seconds: float, applied: bool) -> None:
            for _ in range(round(seconds / 0.010)):
                ns[0] += 10**7
                clock.t += 0.010
                volts = list(node._last_u) if applied else [0.0, 0.0]
                node._on_estimate(StateEstimate(header=_header(stamp_of(ns[0])), position=[0.0,
                                                                                           0.0],
                                                velocity=[0.0, 0.0], has_measurement=True,
                                                measured_position=[0.0, 0.0],
                                                applied_voltage=volts))

        node._publish_diagnostics()
        feed(1.0, applied=True)
        node._publish_diagnostics()
        assert node.published[-1].level[0] == OK, node.published[-1].message
        feed(1.0, applied=False)  # the driver applies 0 V whatever the controller says
        node._publish_diagnostics()
        status = node.published[-1]
        assert status.level[0] == WARN
        # one stop of the motors (0 V applied for 10 ms and more while commanding), counted once
        assert ("the driver stopped the motors while commanding 1 time in the last 1.0 s"
                in status.message)
        assert log.lines[-1][0] == "warn"
    finally:
        node.destroy_node()
