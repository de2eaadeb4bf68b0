"""Vendor errors mid-run with the fake Quanser card (issue 9; RELIABILITY.md).

The hardware driver node (backend ``quanser``, realtime, 250 Hz) runs in this process against the
recording fake of the Quanser HIL API (pantograph_driver/test/fake_quanser.py), the test playing
the controller (1.5 V / -1.5 V; DAC = motor volts / 3). Each vendor error -- a failed encoder
read, a failed analog write (once, or for good), an unplugged card, an expired card watchdog --
must put the outputs at 0 V (or, when the card refuses every write, leave it to the card's own
watchdog, which the driver then no longer reloads) and latch FAULT, reported on /diagnostics
with the vendor's message at level ERROR.
"""
from __future__ import annotations

import sys

import pytest
from std_srvs.srv import SetBool

from ros_testing import ROOT
from test_faults_common import CLI, FakeController, Rig, params

sys.path.insert(0, str(ROOT / "pantograph_driver" / "test"))
import fake_quanser  # noqa: E402  (the recording fake of quanser.hardware)

GAIN = 3.0  # VoltPAQ-X2 amplifier gain [V/V] (pantograph.yaml)
VOLTS = [1.5, -1.5]


@pytest.fixture
def card(rclpy_context, monkeypatch):
    from pantograph_driver.driver_node import ServoDriverNode

    board = fake_quanser.FakeBoard()
    fake_quanser.install(monkeypatch, board)
    rig = Rig()
    ctl = FakeController(rig)
    ctl.voltage = VOLTS
    driver = rig.add("driver", ServoDriverNode("driver", default_backend="quanser", cli_args=CLI,
                                               parameter_overrides=params(rate=250.0, auto_enable=True)))
    ctl.ticks(20)
    assert list(ctl.last.effort) == VOLTS
    assert board.analog == [v / GAIN for v in VOLTS]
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
    assert board.analog == [v / GAIN for v in VOLTS]


def test_encoder_read_failure_gives_0V_and_FAULT(card):
    rig, driver, ctl, board = card
    board.fail("read_encoder", times=1)
    assert_fault_reported(rig, driver, "read_encoder")
    assert zero_written(board)
    n = len(ctl.states)
    rig.spin_until(lambda: len(ctl.states) > n + 10, 5.0, "ticks after the fault")
    assert [list(s.effort) for s in ctl.states[n + 1:]] == [[0.0, 0.0]] * (len(ctl.states) - n - 1)
    assert board.analog == [0.0, 0.0]
    assert_recovers(rig, ctl, board)


def test_analog_write_failure_gives_0V_and_FAULT(card):
    rig, driver, ctl, board = card
    board.fail("write_analog", times=1)
    assert_fault_reported(rig, driver, "write_analog")
    assert zero_written(board)
    rig.spin_for(0.1)
    assert board.analog == [0.0, 0.0]
    assert_recovers(rig, ctl, board)


def test_card_refusing_every_write_leaves_0V_to_the_card_watchdog(card):
    """No write gets through, so the last DAC value stays on the card: the driver latches FAULT and
    stops reloading the card's watchdog, which was armed with 0 V as its expiration state."""
    rig, driver, ctl, board = card
    board.fail("write_analog", times=None)
    assert_fault_reported(rig, driver, "write_analog")
    calls = len(board.calls)
    rig.spin_for(0.3)  # 75 ticks
    assert "watchdog_reload" not in board.names()[calls:], "the driver still reloads the card watchdog"
    assert board.expiration_state == {0: 0.0, 1: 0.0}
    board.expire_watchdog()  # what the card does when its watchdog times out
    assert board.analog == [0.0, 0.0]


def test_card_unplugged_gives_FAULT_and_enable_is_refused_with_the_vendor_message(card):
    rig, driver, ctl, board = card
    board.unplug()
    assert_fault_reported(rig, driver, "removed")
    n = len(ctl.states)
    rig.spin_for(0.3)
    assert len(ctl.states) == n, "joint_states published from a card that cannot be read"
    assert rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
    reply = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
    assert not reply.success and "removed" in reply.message, reply.message
    assert driver.safety.state.name == "FAULT"


def test_shutdown_with_the_card_unplugged_does_not_raise(card):
    """run_node and bringup call on_shutdown() first, then stop the other nodes and finalise the
    bag: a card that cannot confirm 0 V must be reported, not raise past them."""
    rig, driver, ctl, board = card
    board.unplug()
    assert_fault_reported(rig, driver, "removed")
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
