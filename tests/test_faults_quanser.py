"""Vendor errors mid-run with the fake Quanser card (issue 9; RELIABILITY.md).

The hardware driver node (backend ``quanser``, realtime, 250 Hz) runs in this process against the
fake of the Quanser HIL API (pantograph_driver/test/fake_quanser.py: the SDK's error codes and
watchdog semantics), the test playing the controller (1.5 V / -1.5 V; DAC = -motor volts / 3 with
the stock voltage signs). Each vendor error -- a failed encoder
read, a failed analog write (once, or for good), an unplugged card, an expired card watchdog --
must put the outputs at 0 V (or, when the card refuses every write, leave it to the card's own
watchdog, which the driver then no longer reloads) and latch FAULT, reported on /diagnostics
with the vendor's message at level ERROR.

The start-up and per-tick behaviour that a real card would punish: the card watchdog is armed when
the loop starts (not while the rest of the stack is still being built), a watchdog a crashed
process left expired is cleared on open, one ``read_write`` plus one ``watchdog_reload`` per tick
(their cost on /diagnostics), a new pose outside the safe set gets 0 V in the same tick, and the
``--check-signs`` bench check refuses to enable when the signs disagree.
"""
from __future__ import annotations


import pytest
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool

from test_faults_common import CLI, FakeController, Rig, params

import fake_quanser  # the recording fake of quanser.hardware (pantograph_driver/test, pytest.ini)

# amplifier gain [V/V] given to the driver (pantograph.yaml has none: a required choice)
GAIN = 3.0
SIGN = -1.0  # stock voltage_signs (pantograph.yaml): DAC = -motor volts / gain
VOLTS = [1.5, -1.5]
DAC = [SIGN * v / GAIN for v in VOLTS]


def make_driver(rig: Rig, **overrides):
    from pantograph_driver.driver_node import ServoDriverNode

    extra = [Parameter(k.replace("__", "."), value=v) for k, v in overrides.items() if "__" in k]
    plain = {k: v for k, v in overrides.items() if "__" not in k}
    plain.setdefault("rate", 250.0)
    return rig.add("driver", ServoDriverNode(
        "driver", default_backend="quanser", cli_args=CLI,
        parameter_overrides=[*params(**plain), Parameter("quanser.amplifier_gain", value=GAIN),
                             *extra]))


@pytest.fixture
def board(monkeypatch):
    b = fake_quanser.FakeBoard()
    fake_quanser.install(monkeypatch, b)
    return b


@pytest.fixture
def card(rclpy_context, board):
    rig = Rig()
    ctl = FakeController(rig)
    ctl.voltage = VOLTS
    driver = make_driver(rig, auto_enable=True)
    ctl.ticks(20)
    assert list(ctl.last.effort) == VOLTS
    assert board.analog == DAC
    yield rig, driver, ctl, board
    # teardown is not under test: a working card again, so the driver closes cleanly
    board.unplugged = False
    board._failures.clear()
    board.watchdog_expired = False
    rig.close()


def assert_fault_reported(rig: Rig, driver, vendor_text: str) -> None:
    rig.spin_until(lambda: driver.safety.state.name == "FAULT", 5.0, "FAULT")
    values, level, message = rig.diagnostics("driver")
    assert level == 2, f"diagnostics level {level}, message {message!r}"  # DiagnosticStatus.ERROR
    assert message.startswith("FAULT") and vendor_text in message, message
    assert int(values["backend_errors"]) >= 1 and int(values["faults"]) >= 1


def zero_written(board) -> bool:
    return board.analog == [0.0, 0.0] and board.writes()[-1] == [0.0, 0.0]


def assert_recovers(rig: Rig, ctl: FakeController, board) -> None:
    """Acknowledge and enable: the card watchdog is armed again and the command acts again."""
    n = board.names().count("watchdog_start")
    assert rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
    reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
    assert reply.success, reply.message
    assert board.names().count("watchdog_start") == n + 1
    published = len(ctl.states)  # ctl.last may still be a joint_states from before the fault
    rig.spin_until(lambda: len(ctl.states) > published and list(ctl.last.effort) == VOLTS, 5.0,
                   "the command to act again")
    assert board.analog == DAC


def test_read_write_failure_gives_0V_and_FAULT(card):
    """The one call per tick that reads the encoders and writes the outputs (HIL.read_write)."""
    rig, driver, ctl, board = card
    board.fail("read_write", times=1)
    assert_fault_reported(rig, driver, "read_write")
    assert zero_written(board)
    n = len(ctl.states)
    rig.spin_until(lambda: len(ctl.states) > n + 10, 5.0, "ticks after the fault")
    assert [list(s.effort) for s in ctl.states[n + 1:]] == [[0.0, 0.0]] * (len(ctl.states) - n - 1)
    assert board.analog == [0.0, 0.0]
    assert_recovers(rig, ctl, board)


def test_watchdog_reload_failure_gives_0V_and_FAULT(card):
    rig, driver, ctl, board = card
    board.fail("watchdog_reload", times=1)
    assert_fault_reported(rig, driver, "watchdog_reload")
    assert zero_written(board)
    rig.spin_for(0.1)
    assert board.analog == [0.0, 0.0]
    assert_recovers(rig, ctl, board)


def test_card_refusing_every_write_leaves_0V_to_the_card_watchdog(card):
    """No write gets through, so the last DAC value stays on the card.

    The driver latches FAULT and stops reloading the card's watchdog, which was armed with 0 V as
    its expiration state.
    """
    rig, driver, ctl, board = card
    board.fail("read_write", times=None)
    board.fail("write_analog", times=None)
    assert_fault_reported(rig, driver, "read_write")
    calls = len(board.calls)
    rig.spin_for(0.3)  # 75 ticks
    assert "watchdog_reload" not in board.names()[
        calls:], "the driver still reloads the card watchdog"
    assert board.expiration_state == {0: 0.0, 1: 0.0}
    board.expire_watchdog()  # what the card does when its watchdog times out
    assert board.analog == [0.0, 0.0]


def test_card_unplugged_gives_FAULT_and_enable_is_refused_with_the_vendor_message(card):
    rig, driver, ctl, board = card
    board.unplug()
    assert_fault_reported(rig, driver, "not connected")
    n = len(ctl.states)
    rig.spin_for(0.3)
    assert len(ctl.states) == n, "joint_states published from a card that cannot be read"
    assert rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
    reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
    assert not reply.success and "not connected" in reply.message, reply.message
    assert driver.safety.state.name == "FAULT"


def test_shutdown_with_the_card_unplugged_does_not_raise(card):
    """run_node and bringup call on_shutdown() first.

    Then stop the other nodes and finalise the bag: a card that cannot confirm 0 V must be
    reported, not raise past them.
    """
    rig, driver, ctl, board = card
    board.unplug()
    assert_fault_reported(rig, driver, "not connected")
    from pantograph_driver.backend import BackendError

    try:
        driver.on_shutdown()
    except BackendError as exc:
        pytest.fail(f"on_shutdown raised: {exc}")


def test_expired_card_watchdog_gives_FAULT_and_recovers_after_enable(card):
    rig, driver, ctl, board = card
    board.expire_watchdog()  # e.g. the node stalled longer than the card's timeout
    assert board.analog == [0.0, 0.0]
    assert_fault_reported(rig, driver, "watchdog")
    assert board.analog == [0.0, 0.0]
    assert_recovers(rig, ctl, board)
    assert not board.watchdog_expired


# --------------------------------------------------------------------------- start-up and per tick
def test_card_watchdog_is_armed_when_the_loop_starts_not_when_the_node_is_built(rclpy_context,
                                                                                board):
    """In-process bringup builds the other nodes after the driver before anything spins.

    A watchdog armed in the constructor would expire first (and the first write would latch FAULT).
    """
    rig = Rig()
    try:
        ctl = FakeController(rig)
        ctl.voltage = VOLTS
        driver = make_driver(rig, auto_enable=True)
        assert "watchdog_start" not in board.names() and not board.watchdog_running
        ctl.ticks(5)
        names = board.names()
        assert names.count("watchdog_start") == 1
        # armed before the first tick's write
        assert names.index("watchdog_start") < names.index("read_write")
        assert driver.safety.state.name == "ENABLED"
    finally:
        rig.close()


def test_arming_the_card_watchdog_fails_at_the_first_tick_gives_FAULT_once(rclpy_context, board):
    board.fail("watchdog_start", times=None)
    rig = Rig()
    try:
        ctl = FakeController(rig)
        ctl.voltage = VOLTS
        driver = make_driver(rig, auto_enable=True)
        assert_fault_reported(rig, driver, "watchdog_start")
        rig.spin_for(0.2)  # 50 ticks
        assert board.names().count("watchdog_start") == 1, "arming retried every tick"
        assert board.analog == [0.0, 0.0]
        board._failures.clear()
        assert_recovers(rig, ctl, board)  # the acknowledgement re-arms it
    finally:
        rig.close()


def test_a_watchdog_left_expired_by_a_crash_is_cleared_at_start(rclpy_context, board):
    board.crashed_process_left_expired_watchdog()
    rig = Rig()
    try:
        ctl = FakeController(rig)
        ctl.voltage = VOLTS
        driver = make_driver(rig, auto_enable=True)
        ctl.ticks(20)
        assert driver.safety.state.name == "ENABLED" and driver.backend_errors == 0
        assert board.analog == DAC and not board.watchdog_expired
        values, _, _ = rig.diagnostics("driver")
        assert values["backend.stale_watchdog"] == "expired, cleared on open"
    finally:
        rig.close()


def test_two_card_calls_per_tick_and_their_cost_on_diagnostics(card):
    rig, driver, ctl, board = card
    start = len(board.calls)
    rig.diagnostics("driver")  # the window of io_calls_per_tick starts here
    ticks = ctl.ticks(50)
    per_tick = board.names()[start:]
    assert set(per_tick) == {"read_write", "watchdog_reload"}, set(per_tick)
    assert per_tick.count("read_write") >= len(ticks) and "read_encoder" not in per_tick
    values, level, _ = rig.diagnostics("driver")
    assert float(values["backend.io_calls_per_tick"]) == pytest.approx(2.0)
    for call in ("io_read_write", "io_watchdog_reload"):
        assert (float(values[f"backend.{call}_us_median"])
                <= float(values[f"backend.{call}_us_p99"]))
    assert values["backend.amplifier_gain"] == "3.0"
    assert values["backend.voltage_signs"] == "[-1.0, -1.0]"


def test_a_pose_outside_the_safe_set_gets_0V_in_the_same_tick(card):
    """Check the new pose at once; read_write writes the voltage decided on the previous one."""
    rig, driver, ctl, board = card
    start = len(board.calls)
    # servo_a past joint_max 1.2 rad
    board.counts = [round(1.3 / (2 * 3.141592653589793) * 4096), 0]
    rig.spin_until(lambda: driver.safety.state.name == "ESTOPPED", 5.0, "ESTOPPED")
    after = board.calls[start:]
    first = next(i for i, (name, _) in enumerate(after) if name == "read_write")
    assert after[first][1]["buffer"] == DAC  # decided on the pose before
    assert after[first + 1] == ("write_analog", {"channels": [0, 1], "buffer": [0.0, 0.0]})
    assert board.analog == [0.0, 0.0]
    assert "joint limit" in driver.safety.reason


def _fake_bench_clock(monkeypatch, board) -> None:
    from pantograph_driver import sign_check

    monkeypatch.setattr(sign_check, "_sleep", board.advance)
    monkeypatch.setattr(sign_check, "_clock", lambda: board.time)


def test_check_signs_refuses_enable_when_the_signs_disagree(rclpy_context, board, monkeypatch):
    _fake_bench_clock(monkeypatch, board)
    # stock wiring
    board.attach_motors(speed_per_dac_volt=(-1.53 * GAIN,) * 2, dead_zone_dac=(0.25 / GAIN,) * 2)
    rig = Rig()
    try:
        driver = make_driver(rig, check_signs=True, quanser__voltage_signs=[1.0, 1.0])
        printed = driver.sign_check.report()  # what the driver printed
        assert "servo_a" in printed and "DISAGREES" in printed
        assert "voltage_signs: [-1.0, -1.0]" in printed
        # armed for the pulses only
        assert board.analog == [0.0, 0.0] and not board.watchdog_running
        reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
        assert not reply.success and "sign check disagrees" in reply.message, reply.message
        assert driver.safety.state.name == "DISABLED"
        values, _, _ = rig.diagnostics("driver")
        assert values["sign_check.implied_voltage_signs"] == "[-1.0, -1.0]"
    finally:
        rig.close()


def test_check_signs_with_the_stock_defaults_allows_enable(rclpy_context, board, monkeypatch):
    _fake_bench_clock(monkeypatch, board)
    board.attach_motors(speed_per_dac_volt=(-1.53 * GAIN,) * 2, dead_zone_dac=(0.25 / GAIN,) * 2)
    rig = Rig()
    try:
        ctl = FakeController(rig)
        ctl.voltage = VOLTS
        driver = make_driver(rig, check_signs=True)
        assert "signs agree with the parameters" in driver.sign_check.report()
        board.counts = [0, 0]  # back at home (the pulses moved the joints a little)
        driver.backend.zero_encoders()
        reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
        assert reply.success, reply.message
        values, _, _ = rig.diagnostics("driver")
        assert values["sign_check"] == "agrees"
        assert [float(r) for r in values["sign_check.gain_ratios"].strip("[]").split(",")] == \
            pytest.approx([1.0, 1.0], abs=0.05)
    finally:
        rig.close()


def test_driver_without_an_amplifier_gain_refuses_to_start(rclpy_context, board):
    from pantograph_driver.backend import BackendError
    from pantograph_driver.driver_node import ServoDriverNode

    with pytest.raises(BackendError, match="amplifier_gain"):
        ServoDriverNode("driver", default_backend="quanser", cli_args=CLI)
    assert board.open_count == 0
