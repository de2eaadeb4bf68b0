"""QuanserBackend against a fake of the documented HIL API (the card is absent).

The fake (fake_quanser.py) uses the SDK's error codes and watchdog semantics: an expired watchdog
stays expired (across close/open) until watchdog_clear, which fails with -QERR_HIL_WATCHDOG_CLEAR
when nothing had expired. Most scaling tests use gain 3 and signs (+1, +1) (``make``) so that the
DAC values are easy to read; the stock defaults have their own tests.
"""

import math
import sys

import fake_quanser
import numpy as np
import pytest
from fake_quanser import FakeBoard

from pantograph_driver.backend import BackendError, make_backend
from pantograph_driver.quanser_backend import QuanserBackend
from pantograph_driver.sign_check import SignCheckConfig, run_sign_check


@pytest.fixture
def board(monkeypatch):
    b = FakeBoard()
    fake_quanser.install(monkeypatch, b)
    return b


def make(**kwargs) -> QuanserBackend:
    """Return a backend with gain 3 and both signs +1 unless given (the gain has no default)."""
    kwargs.setdefault("amplifier_gain", 3.0)
    kwargs.setdefault("voltage_signs", (1, 1))
    return QuanserBackend(**kwargs)


@pytest.fixture
def opened(board):
    be = make()
    be.open()
    board.calls.clear()
    yield be
    if be.is_open:
        try:
            be.close()
        except BackendError:
            pass


# --------------------------------------------------------------------------- SDK missing
def test_missing_sdk_gives_clear_backend_error(monkeypatch):
    # None in sys.modules makes `import quanser.hardware` raise ImportError.
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    be = QuanserBackend()  # constructing must not need the SDK
    with pytest.raises(BackendError) as info:
        be.open()
    assert str(info.value).startswith("Quanser SDK (quanser.hardware) is not installed: ")
    assert "sim" in str(info.value)
    assert not be.is_open


def test_constructing_and_factory_do_not_import_the_sdk(monkeypatch):
    monkeypatch.delitem(sys.modules, "quanser.hardware", raising=False)
    be = make_backend("quanser", board_identifier="1", amplifier_gain=1.0)
    assert isinstance(be, QuanserBackend)
    assert be.board_identifier == "1" and be.amplifier_gain == 1.0
    assert "quanser.hardware" not in sys.modules


# --------------------------------------------------------------------------- open / close
def test_open_call_sequence(board):
    be = make()
    be.open()
    assert board.names() == [
        "open",
        "watchdog_stop",      # a watchdog left by a crashed process: stopped,
        # and cleared (nothing had expired here: -QERR_HIL_WATCHDOG_CLEAR, ignored)
        "watchdog_clear",
        "write_analog",
        "set_encoder_quadrature_mode",
        "set_encoder_counts",
    ]
    args = dict(board.calls)
    assert args["open"] == {"card_type": "q2_usb", "card_identifier": "0"}
    assert args["write_analog"] == {"channels": [0, 1], "buffer": [0.0, 0.0]}
    assert args["set_encoder_quadrature_mode"] == {"channels": [0, 1], "modes": [4, 4]}
    assert args["set_encoder_counts"] == {"channels": [0, 1], "buffer": [0, 0]}
    assert not board.watchdog_running and board.is_open  # armed by the driver when its loop starts
    assert be.stale_watchdog.startswith("none")
    be.open()  # already open: nothing more happens
    assert board.open_count == 1


def test_arm_watchdog_starts_it_with_0V_expiration_state(board, opened):
    opened.arm_watchdog(0.04)
    assert board.names() == ["watchdog_is_expired", "watchdog_set_analog_expiration_state",
                             "watchdog_start"]
    args = dict(board.calls)
    assert args["watchdog_set_analog_expiration_state"] == {"channels": [0, 1],
                                                            "voltages": [0.0, 0.0]}
    assert args["watchdog_start"] == {"timeout": 0.04}
    assert board.watchdog_running
    opened.disarm_watchdog()
    assert not board.watchdog_running and board.names()[-1] == "watchdog_stop"


def test_open_clears_a_watchdog_a_crashed_process_left_expired(board):
    board.crashed_process_left_expired_watchdog()
    assert board.watchdog_expired and board.analog == [0.0, 0.0]
    be = make()
    be.open()  # without the clear, its 0 V write would be refused and open() would fail
    assert board.names()[:4] == ["open", "watchdog_stop", "watchdog_clear", "write_analog"]
    assert not board.watchdog_expired and be.stale_watchdog == "expired, cleared on open"
    be.write_voltages(np.array([3.0, -3.0]))
    assert board.analog == [1.0, -1.0]
    be.close()


def test_open_fails_on_a_clear_error_other_than_nothing_expired(board):
    board.fail("watchdog_clear", code=fake_quanser.ERR_INVALID_CARD_HANDLE)
    be = make()
    with pytest.raises(BackendError) as info:
        be.open()
    assert "HIL.watchdog_clear" in str(info.value)
    assert info.value.error_code == fake_quanser.ERR_INVALID_CARD_HANDLE
    assert not be.is_open and not board.is_open


def test_open_ignores_a_failing_stop(board):
    board.fail("watchdog_stop", code=-fake_quanser.QERR_INVALID_ARGUMENT)
    be = make()
    be.open()
    assert be.is_open
    be.close()


def test_open_refuses_without_an_amplifier_gain(board):
    be = QuanserBackend()  # constructing without the gain is fine (the driver declares it unset)
    assert be.amplifier_gain is None
    with pytest.raises(BackendError) as info:
        be.open()
    msg = str(info.value)
    assert "amplifier_gain" in msg and "K_AMP = 1" in msg and "gain switch" in msg
    assert board.open_count == 0 and not be.is_open  # the card was not touched
    with pytest.raises(BackendError, match="not open"):
        be.write_voltages(np.zeros(2))


def test_missing_sdk_is_reported_before_a_missing_gain(monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    with pytest.raises(BackendError, match="not installed"):
        QuanserBackend().open()


def test_defaults_are_the_stock_srv02_signs(board):
    """Quanser's SRV-02 example applies voltage = -gain * (command - position).

    A positive DAC voltage decreases the count. With the defaults a positive motor voltage of ours
    raises the angle (K > 0), as every design assumes.
    """
    be = QuanserBackend(amplifier_gain=1.0)
    assert be.encoder_signs == (1.0, 1.0) and be.voltage_signs == (-1.0, -1.0)
    board.attach_motors(speed_per_dac_volt=(-1.53, -1.53))  # stock wiring, gain 1
    be.open()
    be.write_voltages(np.array([2.0, 0.0]))
    assert board.analog == [-2.0, 0.0]
    board.advance(0.1)
    angles = be.read_positions()
    assert angles[0] == pytest.approx(0.306, abs=0.002) and angles[1] == 0.0
    be.close()


def test_open_without_zeroing_and_custom_channels(monkeypatch):
    b = FakeBoard(card_identifier="2", num_encoders=4, num_analog=4)
    fake_quanser.install(monkeypatch, b)
    b.counts = [0, 0, 77, 5]
    be = make(board_identifier="2", encoder_channels=(3, 2), analog_channels=(2, 1),
              zero_on_open=False)
    be.open()
    assert "set_encoder_counts" not in b.names()
    assert dict(b.calls)["set_encoder_quadrature_mode"]["channels"] == [3, 2]
    assert b.counts == [0, 0, 77, 5]
    np.testing.assert_allclose(be.read_positions(), np.array([5, 77]) * 2 * math.pi / 4096)
    be.write_voltages(np.array([3.0, -1.5]))
    assert b.analog[2] == pytest.approx(1.0) and b.analog[1] == pytest.approx(-0.5)


def test_close_writes_zero_then_stops_watchdog_then_closes_and_is_idempotent(board, opened):
    opened.arm_watchdog(0.1)
    opened.write_voltages(np.array([6.0, -3.0]))
    board.calls.clear()
    opened.close()
    assert board.names() == ["write_analog", "watchdog_stop", "close"]
    assert board.writes() == [[0.0, 0.0]]
    assert board.analog == [0.0, 0.0] and not board.is_open and not board.watchdog_running
    opened.close()
    assert board.names() == ["write_analog", "watchdog_stop", "close"]  # nothing new
    with pytest.raises(BackendError, match="not open"):
        opened.read_positions()


def test_context_manager_closes_with_zero_volts(board):
    with make() as be:
        be.write_voltages(np.array([3.0, 3.0]))
        assert board.analog == [1.0, 1.0]
    assert board.analog == [0.0, 0.0] and not board.is_open


def test_open_failure_card_absent(board):
    board.present = False
    be = make()
    with pytest.raises(BackendError) as info:
        be.open()
    msg = str(info.value)
    assert "HIL.open('q2_usb', '0')" in msg
    assert fake_quanser.MESSAGES[fake_quanser.ERR_CARD_NOT_FOUND] in msg
    assert str(fake_quanser.ERR_CARD_NOT_FOUND) in msg
    assert info.value.call == "HIL.open"
    assert info.value.error_code == fake_quanser.ERR_CARD_NOT_FOUND
    assert not be.is_open


@pytest.mark.parametrize("step", ["set_encoder_quadrature_mode", "set_encoder_counts"])
def test_configuration_failure_zeroes_and_closes(board, step):
    board.fail(step)
    be = make()
    with pytest.raises(BackendError) as info:
        be.open()
    assert f"HIL.{step}" in str(info.value)
    assert "Injected failure." in str(info.value)
    assert not be.is_open and not board.is_open
    assert board.names()[-1] == "close"
    assert board.analog == [0.0, 0.0]
    after = board.names()[board.names().index(step):]
    assert "write_analog" in after  # 0 V attempted after the failure


# --------------------------------------------------------------------------- scaling
def test_read_positions_scaling_and_signs(board, opened):
    board.counts = [1024, -2048]
    np.testing.assert_allclose(opened.read_positions(), [math.pi / 2, -math.pi])
    assert dict(board.calls)["read_encoder"] == {"channels": [0, 1]}

    be = make(encoder_signs=(-1, 1), counts_per_rev=2000)
    be.open()  # zeroes the counters
    board.counts = [500, 1]
    np.testing.assert_allclose(be.read_positions(), [-math.pi / 2, 2 * math.pi / 2000])
    be.close()


def test_write_voltages_divides_by_amplifier_gain(board, opened):
    opened.write_voltages(np.array([3.0, -6.0]))
    assert board.writes() == [[1.0, -2.0]]
    np.testing.assert_allclose(opened.last_motor_volts, [3.0, -6.0])
    np.testing.assert_allclose(opened.last_dac_volts, [1.0, -2.0])
    assert opened.dac_clamped == 0


def test_write_voltages_voltage_signs_and_gain_one(board):
    be = make(amplifier_gain=1.0, voltage_signs=(1, -1))
    be.open()
    be.write_voltages(np.array([2.5, 2.5]))
    assert board.analog == [2.5, -2.5]
    np.testing.assert_allclose(be.last_motor_volts, [2.5, 2.5])
    be.close()


def test_hard_clamp_at_motor_limit_and_dac_limit(board):
    be = make()  # gain 3: 10 V at the motor is 3.333 V at the DAC
    be.open()
    be.write_voltages(np.array([40.0, -1e9]))
    assert board.analog == pytest.approx([10.0 / 3.0, -10.0 / 3.0])
    assert be.dac_clamped == 1
    be.close()
    be2 = make(amplifier_gain=1.0, dac_limit=2.0)
    be2.open()
    be2.write_voltages(np.array([5.0, -1.0]))
    assert board.analog == [2.0, -1.0]
    be2.close()


@pytest.mark.parametrize("bad", [np.array([np.nan, 1.0]), np.array([1.0, np.inf]),
                                 np.array([1.0, 2.0, 3.0]), np.array([[1.0, 2.0]]), [1.0]])
def test_bad_voltages_never_reach_the_card(board, opened, bad):
    opened.write_voltages(np.array([3.0, 3.0]))
    with pytest.raises(ValueError, match="write_voltages"):
        opened.write_voltages(bad)
    assert board.writes()[-1] == [0.0, 0.0]  # 0 V instead
    assert all(len(w) == 2
               and all(math.isfinite(x) and abs(x) <= 10 for x in w) for w in board.writes())


def test_zero_encoders(board, opened):
    board.counts = [100, -100]
    opened.zero_encoders()
    assert dict(board.calls)["set_encoder_counts"] == {"channels": [0, 1], "buffer": [0, 0]}
    np.testing.assert_array_equal(opened.read_positions(), [0.0, 0.0])


# --------------------------------------------------------------------------- errors
def test_read_failure_translated_and_outputs_zeroed(board, opened):
    opened.write_voltages(np.array([3.0, 3.0]))
    board.fail("read_encoder", code=-42, message="Encoder read timed out.")
    with pytest.raises(BackendError) as info:
        opened.read_positions()
    msg = str(info.value)
    assert "HIL.read_encoder(channels [0, 1])" in msg and "'q2_usb' board '0'" in msg
    assert "Encoder read timed out." in msg and "error code -42" in msg
    assert "outputs set to 0 V" in msg
    assert info.value.vendor_message == "Encoder read timed out." and info.value.error_code == -42
    assert board.names()[-2:] == ["read_encoder", "write_analog"]
    assert board.analog == [0.0, 0.0]
    board.counts = [4096, 0]
    # recovers once the card does
    np.testing.assert_allclose(opened.read_positions(), [2 * math.pi, 0.0])


def test_write_failure_translated_and_zero_attempted(board, opened):
    opened.write_voltages(np.array([3.0, 3.0]))
    board.fail("write_analog")
    with pytest.raises(BackendError) as info:
        opened.write_voltages(np.array([6.0, 6.0]))
    assert "HIL.write_analog" in str(info.value) and "DAC [2.0, 2.0] V" in str(info.value)
    assert board.writes()[-2:] == [[2.0, 2.0], [0.0, 0.0]]  # failed write, then the 0 V write
    assert board.analog == [0.0, 0.0]


def test_card_unplugged(board, opened):
    opened.write_voltages(np.array([3.0, 3.0]))
    board.unplug()
    with pytest.raises(BackendError) as info:
        opened.read_positions()
    msg = str(info.value)
    assert fake_quanser.MESSAGES[fake_quanser.ERR_DEVICE_REMOVED] in msg
    assert "setting the outputs to 0 V also failed" in msg and "watchdog" in msg
    with pytest.raises(BackendError, match="closing 'q2_usb' board '0'"):
        opened.close()
    assert not opened.is_open
    opened.close()  # idempotent even after a failed close


def test_wrong_dtype_would_be_caught_by_the_fake(board):
    # The fake refuses buffers the real cffi binding would silently reinterpret.
    hil = sys.modules["quanser.hardware"].HIL("q2_usb", "0")
    with pytest.raises(TypeError):
        hil.read_encoder(np.array([0, 1]), 2, np.zeros(2, dtype=np.int32))  # int64 channels
    with pytest.raises(TypeError):
        hil.write_analog(np.array([0, 1], dtype=np.uint32), 2, np.zeros(2, dtype=np.float32))
    with pytest.raises(TypeError):
        hil.write_analog(np.array([0, 1], dtype=np.uint32), 3, np.zeros(2))


def test_non_vendor_exception_still_zeroes_outputs(board, opened, monkeypatch):
    opened.write_voltages(np.array([3.0, 3.0]))
    monkeypatch.setattr(opened, "_counts", np.zeros(2, dtype=np.int64))  # a bug: wrong dtype
    with pytest.raises(TypeError):
        opened.read_positions()
    assert board.analog == [0.0, 0.0]


# --------------------------------------------------------------------------- watchdog
def test_kick_and_expiry(board, opened):
    opened.kick_watchdog()
    assert board.names() == []  # not armed yet: nothing to reload
    opened.arm_watchdog(0.1)
    board.calls.clear()
    opened.kick_watchdog()
    assert board.names() == ["watchdog_reload"]
    opened.write_voltages(np.array([3.0, -3.0]))
    board.expire_watchdog()
    assert board.analog == [0.0, 0.0]  # the card itself went to 0 V
    with pytest.raises(BackendError, match="watchdog .* expired"):
        opened.kick_watchdog()
    with pytest.raises(BackendError, match="HIL.write_analog"):
        opened.write_voltages(np.array([3.0, 3.0]))
    board.calls.clear()
    opened.arm_watchdog(0.2)
    assert board.names() == ["watchdog_stop", "watchdog_clear",
                             "watchdog_set_analog_expiration_state", "watchdog_start"]
    assert board.watchdog_timeout == 0.2 and not board.watchdog_expired
    opened.kick_watchdog()
    opened.write_voltages(np.array([3.0, 3.0]))
    assert board.analog == [1.0, 1.0]


def test_arm_watchdog_validates_timeout(opened):
    for bad in (0.0, -1.0, math.nan, "0.1"):
        with pytest.raises(ValueError, match="timeout_s"):
            opened.arm_watchdog(bad)


# --------------------------------------------------------------------------- construction
@pytest.mark.parametrize("kwargs, word", [
    ({"amplifier_gain": 0.0}, "amplifier_gain"),
    ({"amplifier_gain": math.nan}, "amplifier_gain"),
    ({"dac_limit": 12.0}, "dac_limit"),
    ({"motor_voltage_limit": 24.0}, "motor_voltage_limit"),
    ({"counts_per_rev": 0}, "counts_per_rev"),
    ({"counts_per_rev": 4096.5}, "counts_per_rev"),
    ({"encoder_channels": (0,)}, "encoder_channels"),
    ({"encoder_channels": (1, 1)}, "encoder_channels"),
    ({"analog_channels": (0, -1)}, "analog_channels"),
    ({"encoder_signs": (1, 2)}, "encoder_signs"),
    ({"voltage_signs": (0, 1)}, "voltage_signs"),
    ({"board_type": ""}, "board_type"),
])
def test_constructor_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        QuanserBackend(**kwargs)


# --------------------------------------------------------------------------- the fake itself
def test_fake_watchdog_semantics_follow_the_sdk_documentation(board):
    """What the backend relies on, as documented.

    hil.py watchdog_* docstrings, QUARC's generated start-up code: clear fails when nothing
    expired; an expiry refuses writes until cleared; stop does not clear it; it survives
    close/open.
    """
    hw = sys.modules["quanser.hardware"]
    ch = np.array([0, 1], dtype=np.uint32)
    card = hw.HIL("q2_usb", "0")
    with pytest.raises(hw.HILError) as info:
        card.watchdog_clear()
    assert info.value.error_code == -599 == -fake_quanser.QERR_HIL_WATCHDOG_CLEAR
    card.watchdog_set_analog_expiration_state(ch, 2, np.zeros(2))
    card.watchdog_start(0.1)
    card.write_analog(ch, 2, np.array([1.0, 1.0]))
    board.expire_watchdog()
    assert board.analog == [0.0, 0.0] and card.watchdog_reload() is False
    with pytest.raises(hw.HILError):
        card.write_analog(ch, 2, np.array([1.0, 1.0]))
    card.watchdog_stop()
    assert card.watchdog_is_expired()
    card.close()
    card = hw.HIL("q2_usb", "0")
    assert card.watchdog_is_expired()  # the card's state, not the handle's
    card.watchdog_clear()
    card.write_analog(ch, 2, np.array([1.0, 1.0]))
    assert board.analog == [1.0, 1.0]
    card.close()


# --------------------------------------------------------------------------- one call per tick
def test_exchange_is_one_read_write_call(board, opened):
    board.counts = [1024, -2048]
    angles = opened.exchange(np.array([3.0, -6.0]))
    assert board.names() == ["read_write"]
    call = dict(board.calls)["read_write"]
    assert call == {"channels": [0, 1], "buffer": [1.0, -2.0], "encoder_channels": [0, 1]}
    np.testing.assert_allclose(angles, [math.pi / 2, -math.pi])
    assert board.analog == [1.0, -2.0]
    np.testing.assert_allclose(opened.last_motor_volts, [3.0, -6.0])


def test_exchange_reads_before_it_writes(board):
    """HIL.read_write reads, then writes: the angles returned are those before this write."""
    be = make(amplifier_gain=1.0)
    board.attach_motors(speed_per_dac_volt=(1.0, 1.0))
    be.open()
    be.exchange(np.array([2.0, 0.0]))
    board.advance(0.5)  # 1 rad
    first = be.exchange(np.array([0.0, 0.0]))
    assert first[0] == pytest.approx(1.0, abs=0.002)
    assert be.exchange(np.array([0.0, 0.0]))[0] == pytest.approx(first[0])
    be.close()


@pytest.mark.parametrize("bad", [np.array([np.nan, 1.0]), np.array([1.0, 2.0, 3.0]), "1", None])
def test_exchange_refuses_bad_voltages_and_writes_0V(board, opened, bad):
    opened.exchange(np.array([3.0, 3.0]))
    with pytest.raises(ValueError, match="exchange"):
        opened.exchange(bad)
    assert board.writes()[-1] == [0.0, 0.0] and board.analog == [0.0, 0.0]
    assert board.names()[-1] == "write_analog"  # no read_write with the bad values


def test_exchange_failure_translated_and_zeroed(board, opened):
    opened.exchange(np.array([3.0, 3.0]))
    board.fail("read_write", code=fake_quanser.ERR_DEVICE_REMOVED)
    with pytest.raises(BackendError) as info:
        opened.exchange(np.array([6.0, 6.0]))
    assert "HIL.read_write" in str(info.value)
    assert info.value.error_code == fake_quanser.ERR_DEVICE_REMOVED
    assert board.analog == [0.0, 0.0]


def test_exchange_after_expiry_is_refused_by_the_card(board, opened):
    opened.arm_watchdog(0.1)
    opened.exchange(np.array([3.0, 3.0]))
    board.expire_watchdog()
    with pytest.raises(BackendError, match="HIL.read_write"):
        opened.exchange(np.array([3.0, 3.0]))
    assert board.analog == [0.0, 0.0]


def test_diagnostics_report_the_cost_of_each_per_tick_call(board, opened):
    opened.arm_watchdog(0.1)
    for _ in range(10):
        opened.exchange(np.array([0.3, 0.3]))
        opened.kick_watchdog()
    d = opened.diagnostics()
    assert d["io_calls"] == 20
    for call in ("io_read_write", "io_watchdog_reload"):
        assert 0.0 <= d[f"{call}_us_median"] <= d[f"{call}_us_p99"] <= d[f"{call}_us_max"]
    assert "io_read_encoder_us_median" not in d  # not called
    assert d["amplifier_gain"] == 3.0 and d["voltage_signs"] == [1.0, 1.0]


# --------------------------------------------------------------------------- sign check


def stock_motors(board, true_gain: float = 1.0) -> None:
    """Two stock SRV02s behind a VoltPAQ set to ``true_gain``.

    K 1.53 rad/(V s) at the motor, dead zone 0.25 V, a positive DAC voltage decreasing the count.
    """
    board.attach_motors(speed_per_dac_volt=(-1.53 * true_gain,) * 2,
                        dead_zone_dac=(0.25 / true_gain,) * 2)


def check(board, be, **config):
    return run_sign_check(be, SignCheckConfig(**config), sleep=board.advance,
                          clock=lambda: board.time)


def stock_check(board, true_gain: float = 1.0, **backend):
    """Run the sign check on stock motors (:func:`stock_motors`).

    Through a backend opened with ``backend`` (amplifier gain 1 unless given); return the backend
    and the result.
    """
    stock_motors(board, true_gain)
    be = QuanserBackend(**{"amplifier_gain": 1.0, **backend})
    be.open()
    return be, check(board, be)


def test_sign_check_agrees_with_the_stock_defaults(board):
    be, result = stock_check(board)
    assert result.agrees and result.refusal() is None
    assert result.implied_voltage_signs == (-1.0, -1.0)
    for joint in result.joints:
        assert joint.moved > 0 and joint.gain_ratio == pytest.approx(1.0, abs=0.03)
    assert result.gain_warnings == []
    assert "signs agree" in result.report()
    assert board.analog == [0.0, 0.0] and board.writes()[-1] == [0.0, 0.0]
    pulses = [w for w in board.writes() if w != [0.0, 0.0]]
    assert {tuple(w) for w in pulses} == {(-1.0, 0.0), (0.0, -1.0)}  # one joint at a time, 1 V
    be.close()


def test_sign_check_refuses_the_old_plus_one_signs_on_stock_wiring(board):
    be, result = stock_check(board, voltage_signs=(1, 1))
    assert not result.agrees
    assert result.implied_voltage_signs == (-1.0, -1.0)
    assert all(j.moved < 0 for j in result.joints)
    assert "set quanser.voltage_signs: [-1.0, -1.0]" in result.refusal()
    assert board.analog == [0.0, 0.0]
    be.close()


def test_sign_check_warns_when_the_gain_switch_is_not_the_configured_gain(board):
    be, result = stock_check(board, true_gain=3.0)
    assert result.agrees  # the signs are right; the gain is not
    for joint in result.joints:
        assert joint.gain_ratio == pytest.approx(3.0, rel=0.05)
        assert abs(joint.moved) < 0.2 + 5 * 0.002 * 1.53 * 3  # ended at the excursion limit
        assert joint.duration < 0.2
    assert len(result.gain_warnings) == 2 and "about 3 V/V" in result.gain_warnings[0]
    assert "WARNING" in result.report()
    be.close()


def test_sign_check_small_gain_error_is_not_claimed(board):
    be, result = stock_check(board, true_gain=1.3)
    assert result.agrees and result.gain_warnings == []
    be.close()


def test_sign_check_a_joint_that_does_not_move_refuses(board):
    # B's amplifier off
    board.attach_motors(speed_per_dac_volt=(-1.53, 0.0), dead_zone_dac=(0.25, 0.25))
    be = QuanserBackend(amplifier_gain=1.0)
    be.open()
    result = check(board, be)
    assert not result.agrees and result.joints[1].implied_voltage_sign is None
    assert "servo_b did not move" in result.refusal()
    be.close()


def test_sign_check_writes_0V_when_a_read_fails_mid_pulse(board):
    stock_motors(board)
    be = QuanserBackend(amplifier_gain=1.0)
    be.open()
    board.calls.clear()
    reads = {"n": 0}
    real = be.read_positions

    def failing():
        reads["n"] += 1
        if reads["n"] == 5:
            board.fail("read_encoder")
        return real()

    be.read_positions = failing
    with pytest.raises(BackendError):
        check(board, be)
    assert board.analog == [0.0, 0.0] and board.writes()[-1] == [0.0, 0.0]
    be.close()


@pytest.mark.parametrize("kwargs, word", [({"pulse_voltage": 5.0}, "at most 3 V"),
                                          ({"pulse_voltage": 0.2}, "dead zone"),
                                          ({"pulse_time": 0.0}, "pulse_time"),
                                          ({"sample_period": 1.0}, "sample_period")])
def test_sign_check_config_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        SignCheckConfig(**kwargs)
