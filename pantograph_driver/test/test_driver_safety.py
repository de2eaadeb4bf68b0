"""The driver's safety layer: every rule of pantograph_driver.safety."""

import math

import numpy as np
import pytest

from pantograph_driver.safety import (
    HARD_VOLTAGE_LIMIT,
    SafetyConfig,
    SafetyLayer,
    SafetyState,
)

T = 0.001  # tick period used in most tests
HOME = np.zeros(2)


def layer(**kw):
    kw.setdefault("period", T)
    kw.setdefault("slew_rate", math.inf)
    s = SafetyLayer(SafetyConfig(**kw))
    assert s.enable(True)
    return s


class Clock:
    """Drives a layer tick by tick like the driver does."""

    def __init__(self, s, period=T):
        self.s, self.period, self.k = s, period, 0

    @property
    def now(self):
        return self.k * self.period

    def tick(self, cmd=None, pos=HOME):
        """Optionally submit a command answering the previous tick, then output."""
        if cmd is not None:
            assert self.s.submit_command(cmd, max(self.k - 1, 0) * self.period)
        out = self.s.output(self.now, pos).copy()
        self.k += 1
        return out


# --------------------------------------------------------------------------- config
@pytest.mark.parametrize("kw, word", [
    ({"voltage_limit": 10.5}, "voltage_limit"),
    ({"voltage_limit": 0.0}, "voltage_limit"),
    ({"voltage_limit": math.nan}, "voltage_limit"),
    ({"voltage_limit": math.inf}, "voltage_limit"),
    ({"voltage_limit": "5"}, "voltage_limit"),
    ({"slew_rate": 0.0}, "slew_rate"),
    ({"slew_rate": math.nan}, "slew_rate"),
    ({"watchdog_periods": 0}, "watchdog_periods"),
    ({"watchdog_periods": 2.5}, "watchdog_periods"),
    ({"watchdog_periods": True}, "watchdog_periods"),
    ({"period": 0.0}, "period"),
    ({"max_command_age": 0.0005}, "max_command_age"),
    ({"max_command_age": -1.0}, "max_command_age"),
    ({"joint_min": (0.0, 0.0), "joint_max": (1.0, 0.0)}, "servo_b"),
    ({"joint_min": (0.0,)}, "joint_min"),
    ({"joint_max": (1.0, math.nan)}, "joint_max"),
    ({"workspace_guard": 3}, "workspace_guard"),
])
def test_config_validation(kw, word):
    with pytest.raises(ValueError, match=word):
        SafetyConfig(**kw)


def test_config_normalises_and_reports_watchdog_time():
    c = SafetyConfig(voltage_limit=6, joint_min=[-1, -2], joint_max=np.array([1.0, 2.0]),
                     watchdog_periods=np.int64(4), period=0.005, max_command_age=0.02)
    assert c.voltage_limit == 6.0 and isinstance(c.voltage_limit, float)
    assert c.joint_min == (-1.0, -2.0) and c.joint_max == (1.0, 2.0)
    assert c.watchdog_periods == 4 and type(c.watchdog_periods) is int
    assert c.watchdog_time == pytest.approx(0.02)
    assert SafetyConfig().voltage_limit == HARD_VOLTAGE_LIMIT == 10.0
    with pytest.raises(ValueError):
        SafetyLayer("not a config")


# --------------------------------------------------------------------------- states
def test_starts_disabled_and_gives_zero():
    s = SafetyLayer(SafetyConfig(period=T))
    assert s.state is SafetyState.DISABLED
    assert not s.submit_command([5.0, 5.0], 0.0)
    assert s.rejected_not_enabled == 1
    np.testing.assert_array_equal(s.output(0.0, HOME), [0.0, 0.0])


def test_command_passes_through_when_enabled():
    s = layer()
    c = Clock(s)
    c.tick()
    np.testing.assert_array_equal(c.tick([1.5, -2.0]), [1.5, -2.0])
    assert s.accepted == 1
    np.testing.assert_array_equal(s.last_output, [1.5, -2.0])


def test_disable_gives_zero_and_discards_the_held_command():
    s = layer()
    c = Clock(s)
    c.tick([3.0, 3.0])
    assert s.enable(False) and s.state is SafetyState.DISABLED
    assert s.status()["last_command"] is None
    np.testing.assert_array_equal(c.tick(), [0.0, 0.0])
    assert s.enable(True)
    np.testing.assert_array_equal(c.tick(), [0.0, 0.0])  # old command is not re-applied
    np.testing.assert_array_equal(c.tick([1.0, 1.0]), [1.0, 1.0])


def test_output_is_a_read_only_view_and_positions_are_checked():
    s = layer()
    out = s.output(0.0, HOME)
    with pytest.raises(ValueError):
        out[0] = 5.0
    for bad in ([0.0], [0.0, 0.0, 0.0], None, 1.0, ["a", "b"]):
        with pytest.raises(ValueError, match="positions"):
            s.output(0.001, bad)
    for bad in (math.nan, math.inf, "0", None):
        with pytest.raises(ValueError, match="now"):
            s.output(bad, HOME)


# --------------------------------------------------------------------------- clamp / slew
def test_clamp_to_voltage_limit():
    s = layer(voltage_limit=6.0)
    c = Clock(s)
    c.tick()
    np.testing.assert_array_equal(c.tick([50.0, -7.0]), [6.0, -6.0])
    np.testing.assert_array_equal(c.tick([5.0, -7.0]), [5.0, -6.0])
    np.testing.assert_array_equal(c.tick([5.0, 2.0]), [5.0, 2.0])
    assert s.clamped == 2


def test_slew_limit_up_and_down():
    s = layer(slew_rate=100.0, period=0.01, max_command_age=0.05)  # 1 V per tick
    c = Clock(s, period=0.01)
    c.tick()
    ups = [c.tick([4.5, -2.0])[0]]
    ups += [c.tick()[0] for _ in range(5)]
    np.testing.assert_allclose(ups, [1.0, 2.0, 3.0, 4.0, 4.5, 4.5])
    assert s.slew_limited == 4
    downs = [c.tick([2.0, 0.0])[0] for _ in range(3)]
    np.testing.assert_allclose(downs, [3.5, 2.5, 2.0])


def test_slew_uses_measured_dt_capped_at_the_period():
    s = layer(slew_rate=100.0, period=0.01, max_command_age=1.0)
    s.output(0.0, HOME)
    assert s.submit_command([10.0, 10.0], 0.0)
    assert s.output(0.005, HOME)[0] == pytest.approx(0.5)   # half a period: half the step
    # a late tick never allows more than one period
    assert s.output(0.5, HOME)[0] == pytest.approx(1.5)
    # no time passed: nominal period assumed
    assert s.output(0.5, HOME)[0] == pytest.approx(2.5)


def test_stops_are_immediate_not_slewed():
    s = layer(slew_rate=100.0, period=0.01, max_command_age=0.05)
    c = Clock(s, period=0.01)
    c.tick()
    for _ in range(6):
        c.tick([5.0, 5.0])
    s.estop("test")
    np.testing.assert_array_equal(c.tick(), [0.0, 0.0])


# --------------------------------------------------------------------------- watchdog
def test_watchdog_after_n_periods():
    s = layer(watchdog_periods=3)
    c = Clock(s)
    c.tick()
    outs = [c.tick([2.0, -1.0])[0]] + [c.tick()[0] for _ in range(5)]
    # held for 2 ticks without a new command, 0 V at the 3rd
    assert outs == [2.0, 2.0, 2.0, 0.0, 0.0, 0.0]
    assert s.watchdog_trips == 1  # one trip, not one per tick
    assert s.status()["watchdog_expired"] is True
    assert c.tick([1.0, 1.0])[0] == 1.0  # a new valid command resumes
    assert s.status()["watchdog_expired"] is False
    assert s.state is SafetyState.ENABLED


def test_watchdog_trips_when_no_command_ever_arrives():
    s = layer(watchdog_periods=2)
    c = Clock(s)
    outs = [c.tick()[0] for _ in range(4)]
    assert outs == [0.0] * 4 and s.watchdog_trips == 1


def test_invalid_commands_do_not_feed_the_watchdog():
    s = layer(watchdog_periods=2)
    c = Clock(s)
    c.tick()
    assert c.tick([3.0, 3.0])[0] == 3.0
    assert not s.submit_command([math.nan, 0.0], c.now)
    assert c.tick()[0] == 3.0
    assert not s.submit_command([1.0, 2.0, 3.0], c.now)
    assert c.tick()[0] == 0.0


# --------------------------------------------------------------------------- rejection
@pytest.mark.parametrize("cmd, counter", [
    ([math.nan, 1.0], "rejected_nonfinite"),
    ([1.0, math.inf], "rejected_nonfinite"),
    (np.array([-math.inf, 0.0]), "rejected_nonfinite"),
    ([1.0], "rejected_wrong_size"),
    ([1.0, 2.0, 3.0], "rejected_wrong_size"),
    (np.zeros((2, 1)), "rejected_wrong_size"),
    (np.zeros(0), "rejected_wrong_size"),
    (None, "rejected_wrong_size"),
    (3.0, "rejected_wrong_size"),
    ("12", "rejected_invalid"),
    (["a", "b"], "rejected_invalid"),
    ([[1.0], [2.0]], "rejected_invalid"),
    (np.array([1 + 1j, 0]), "rejected_invalid"),
])
def test_bad_commands_rejected_counted_and_change_nothing(cmd, counter):
    s = layer()
    c = Clock(s)
    c.tick()
    c.tick([2.0, 2.0])
    before = s.status()
    assert not s.submit_command(cmd, c.now - T)
    assert getattr(s, counter) == 1
    assert s.last_rejection
    after = s.status()
    assert after["last_command"] == before["last_command"] == [2.0, 2.0]
    assert after["accepted"] == before["accepted"]
    np.testing.assert_array_equal(c.tick(), [2.0, 2.0])


def test_non_finite_or_bad_stamp_rejected():
    s = layer()
    s.output(0.0, HOME)
    assert not s.submit_command([1.0, 1.0], math.nan)
    assert s.rejected_nonfinite == 1
    assert not s.submit_command([1.0, 1.0], "yesterday")
    assert s.rejected_invalid == 1
    with pytest.raises(ValueError, match="now"):
        s.submit_command([1.0, 1.0], 0.0, now=math.nan)


def test_stale_and_future_commands_against_the_last_tick():
    s = layer(max_command_age=0.01)
    s.output(1.0, HOME)  # newest joint_states stamp: 1.0 s
    assert not s.submit_command([1.0, 1.0], 0.98)
    assert s.rejected_stale == 1 and "stale" in s.last_rejection
    assert not s.submit_command([1.0, 1.0], 1.02)
    assert s.rejected_future == 1
    assert s.submit_command([1.0, 1.0], 0.995)
    assert s.output(1.001, HOME)[0] == 1.0


def test_stale_against_explicit_now():
    s = layer(max_command_age=0.01)
    s.output(0.0, HOME)
    assert not s.submit_command([1.0, 1.0], 0.0, now=0.05)
    assert s.rejected_stale == 1
    assert s.submit_command([1.0, 1.0], 0.045, now=0.05)


def test_out_of_order_rejected_equal_stamp_replaces():
    s = layer(max_command_age=0.1)
    s.output(0.05, HOME)
    assert s.submit_command([1.0, 1.0], 0.05)
    assert not s.submit_command([2.0, 2.0], 0.04)
    assert s.rejected_out_of_order == 1
    assert s.submit_command([3.0, 3.0], 0.05)
    assert s.output(0.051, HOME)[0] == 3.0


# --------------------------------------------------------------------------- e-stop
def test_estop_latches_until_acknowledged():
    s = layer()
    c = Clock(s)
    c.tick([4.0, 4.0])
    s.estop("button")
    assert s.state is SafetyState.ESTOPPED and s.reason == "button"
    for _ in range(3):
        assert not s.submit_command([4.0, 4.0], c.now - T)
        np.testing.assert_array_equal(c.tick(), [0.0, 0.0])
    assert not s.enable(True)  # refused while latched
    assert s.state is SafetyState.ESTOPPED and s.enable_refused == 1
    assert "ESTOPPED" in s.last_refusal
    s.estop("again")
    assert s.reason == "button" and s.estops == 2
    assert s.enable(False) and s.state is SafetyState.DISABLED
    assert "button" in s.reason
    assert s.enable(True) and s.state is SafetyState.ENABLED
    np.testing.assert_array_equal(c.tick(), [0.0, 0.0])  # the pre-stop command is gone
    np.testing.assert_array_equal(c.tick([1.0, 1.0]), [1.0, 1.0])


def test_estop_while_disabled_also_latches_and_reset_clears():
    s = SafetyLayer(SafetyConfig(period=T))
    s.estop()
    assert not s.enable(True)
    s.reset()
    assert s.state is SafetyState.DISABLED and s.enable(True)


def test_fault_latches_and_estop_does_not_downgrade_it():
    s = layer()
    s.fault("HIL.read_encoder failed")
    s.estop()
    assert s.state is SafetyState.FAULT and s.reason == "HIL.read_encoder failed"
    assert not s.enable(True)
    assert s.enable(False) and s.enable(True)


def test_non_finite_position_is_a_fault():
    s = layer()
    c = Clock(s)
    c.tick([2.0, 2.0])
    np.testing.assert_array_equal(c.tick(pos=np.array([0.0, math.nan])), [0.0, 0.0])
    assert s.state is SafetyState.FAULT and "non-finite joint position" in s.reason


# --------------------------------------------------------------------------- limits
def test_joint_limit_latches_estop_and_refuses_enable_until_back_inside():
    s = layer(joint_min=(-0.5, -1.0), joint_max=(0.5, 1.0))
    c = Clock(s)
    c.tick([2.0, 2.0], pos=np.array([0.4, 0.0]))
    assert c.tick(pos=np.array([0.49, 0.0]))[0] == 2.0
    np.testing.assert_array_equal(c.tick(pos=np.array([0.51, 0.0])), [0.0, 0.0])
    assert s.state is SafetyState.ESTOPPED and s.limit_trips == 1
    assert "servo_a" in s.reason and "0.5100" in s.reason
    assert s.enable(False)
    c.tick(pos=np.array([0.52, 0.0]))
    assert not s.enable(True)  # still outside
    assert "outside the safe set" in s.last_refusal and s.state is SafetyState.DISABLED
    c.tick(pos=np.array([0.45, 0.0]))  # moved back by hand
    assert s.enable(True)
    assert c.tick([1.0, 1.0], pos=np.array([0.45, 0.0]))[0] == 1.0


def test_lower_joint_limit_of_servo_b():
    s = layer(joint_min=(-0.5, -0.2), joint_max=(0.5, 0.2))
    c = Clock(s)
    c.tick([1.0, 1.0])
    c.tick(pos=np.array([0.0, -0.25]))
    assert s.state is SafetyState.ESTOPPED and "servo_b" in s.reason


def test_workspace_guard_violation_latches_estop():
    calls = []

    def guard(a, b):
        calls.append((a, b))
        return ["constraint 3: alpha below 20 deg"] if a + b > 1.0 else []

    s = layer(workspace_guard=guard)
    c = Clock(s)
    c.tick([1.0, 1.0], pos=np.array([0.3, 0.3]))
    assert c.tick(pos=np.array([0.4, 0.5]))[0] == 1.0
    np.testing.assert_array_equal(c.tick(pos=np.array([0.6, 0.5])), [0.0, 0.0])
    assert s.state is SafetyState.ESTOPPED and "constraint 3" in s.reason
    assert calls[-1] == (0.6, 0.5)
    assert s.status()["violations"] == ["workspace: constraint 3: alpha below 20 deg"]


def test_workspace_guard_that_raises_is_a_fault():
    def guard(a, b):
        raise ZeroDivisionError("singular")

    s = layer(workspace_guard=guard)
    np.testing.assert_array_equal(s.output(0.0, HOME), [0.0, 0.0])
    assert s.state is SafetyState.FAULT and "ZeroDivisionError" in s.reason


def test_reconfigure_clamps_the_held_output():
    s = layer(slew_rate=1000.0)
    c = Clock(s)
    c.tick()
    for _ in range(20):
        c.tick([8.0, -8.0])
    s.reconfigure(SafetyConfig(voltage_limit=3.0, slew_rate=1000.0, period=T))
    np.testing.assert_array_equal(s.last_output, [3.0, -3.0])
    np.testing.assert_array_equal(c.tick([8.0, -8.0]), [3.0, -3.0])
    with pytest.raises(ValueError):
        s.reconfigure({"voltage_limit": 3.0})


def test_status_has_state_reason_and_counters():
    s = layer()
    c = Clock(s)
    c.tick([20.0, 0.0])
    s.submit_command([math.nan, 0.0], c.now)
    st = s.status()
    for key in ("state", "reason", "rejected_nonfinite", "rejected_wrong_size", "rejected_stale",
                "watchdog_trips", "clamped", "slew_limited", "last_output", "voltage_limit",
                "watchdog_time", "ticks"):
        assert key in st
    assert st["state"] == "ENABLED" and st["rejected_nonfinite"] == 1 and st["clamped"] == 1
    assert st["last_output"] == [10.0, 0.0] and st["ticks"] == 1
    assert s.counters["accepted"] == 1


# --------------------------------------------------------------------------- garbage
def _garbage(rng):
    kind = rng.integers(0, 10)
    if kind == 0:
        return rng.normal(0.0, 1e6, size=2)
    if kind == 1:
        v = rng.normal(0.0, 20.0, size=2)
        v[rng.integers(0, 2)] = rng.choice([np.nan, np.inf, -np.inf])
        return v
    if kind == 2:
        return rng.normal(size=int(rng.integers(0, 5)))
    if kind == 3:
        return list(rng.uniform(-1e300, 1e300, size=2))
    if kind == 4:
        return None
    if kind == 5:
        return rng.normal(size=(2, 2))
    if kind == 6:
        return [float(rng.normal()), "x"]
    return rng.uniform(-15.0, 15.0, size=2)


def test_random_garbage_never_exceeds_the_clamp_or_the_slew_limit():
    rng = np.random.default_rng(20240611)
    lim, slew, period = 7.5, 500.0, 0.002
    s = SafetyLayer(SafetyConfig(voltage_limit=lim, slew_rate=slew, period=period,
                                 watchdog_periods=5, max_command_age=0.01,
                                 joint_min=(-1.0, -1.0), joint_max=(1.0, 1.0)))
    s.enable(True)
    prev = np.zeros(2)
    now = 0.0
    nonzero = 0
    for _ in range(5000):
        dt = period * rng.uniform(0.2, 3.0)
        now += dt
        r = rng.random()
        if r < 0.01:
            s.estop("random")
        elif r < 0.03:
            s.enable(bool(rng.integers(0, 2)))
        for _ in range(int(rng.integers(0, 3))):
            stamp = (now - rng.choice([0.0, period, 0.005, 0.05, -0.05])
                     if rng.random() < 0.95 else np.nan)
            s.submit_command(_garbage(rng), stamp)
        pos = (rng.uniform(-1.2, 1.2, size=2) if rng.random() < 0.02
               else rng.uniform(-0.9, 0.9, size=2))
        out = s.output(now, pos).copy()
        assert out.shape == (2,) and np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= lim)
        if s.state is not SafetyState.ENABLED:
            assert np.all(out == 0.0)
        if np.any(out != 0.0):
            nonzero += 1
            # slew-limited from the previous output (0 V after any stop), dt capped at the period
            assert np.all(np.abs(out - prev) <= slew * min(dt, period) + 1e-9)
        prev = out
        if s.state is not SafetyState.ENABLED and rng.random() < 0.5:
            s.enable(False)
            s.enable(True)
    assert nonzero > 500  # the test really drove the motors, not only zeros
    assert s.rejected_nonfinite > 0 and s.rejected_wrong_size > 0 and s.rejected_stale > 0
    assert s.clamped > 0 and s.slew_limited > 0 and s.limit_trips > 0


# --------------------------------------------------------------------------- check_pose
def test_check_pose_latches_estop_without_counting_a_tick():
    """A pose read by the write-and-read call is checked at once.

    For a backend whose one call writes the voltage decided on the previous pose and reads the new
    one: the new pose is checked at once, as output() would check it.
    """
    layer = SafetyLayer(SafetyConfig(period=0.001, joint_min=(-1.2, -1.2), joint_max=(1.2, 1.2)))
    layer.output(0.0, [0.0, 0.0])
    assert layer.enable(True)
    ticks = layer.ticks
    assert layer.check_pose([0.1, -0.1]) is True and layer.state is SafetyState.ENABLED
    assert layer.check_pose([1.3, 0.0]) is False
    assert layer.state is SafetyState.ESTOPPED and "joint limit" in layer.reason
    assert layer.ticks == ticks and layer.limit_trips == 1
    assert layer.check_pose([1.3, 0.0]) is True  # already latched: 0 V was written at the trip
    with pytest.raises(ValueError, match="check_pose"):
        layer.check_pose([1.0])


def test_check_pose_non_finite_latches_fault():
    layer = SafetyLayer(SafetyConfig(period=0.001))
    assert layer.check_pose([float("nan"), 0.0]) is False
    assert layer.state is SafetyState.FAULT


def test_check_pose_guard_that_raises_stops_the_motors():
    def broken(a, b):
        raise RuntimeError("boom")

    layer = SafetyLayer(SafetyConfig(period=0.001))
    layer.output(0.0, [0.0, 0.0])
    assert layer.enable(True)
    layer.reconfigure(SafetyConfig(period=0.001, workspace_guard=broken))
    assert layer.check_pose([0.0, 0.0]) is False and layer.state is SafetyState.FAULT


# ------------------------------------------------------------------ events (logged once each by
# the node)
def test_every_safety_event_is_reported_once_with_its_reason():
    """Each safety event reaches ``on_event`` exactly once, with the reason.

    An e-stop, a limit trip, a refused enable, a watchdog trip and an acknowledgement (the driver
    node logs them).
    """
    events = []
    s = layer(watchdog_periods=3, joint_min=(-1.2, -1.2), joint_max=(1.2, 1.2))
    s.on_event = lambda kind, reason: events.append((kind, reason))
    s.submit_command([1.0, 1.0], 0.0)
    for k in range(6):  # one command, then silence: the watchdog trips once, not on every tick
        s.output(k * T, HOME)
    assert events == [("watchdog", events[0][1])] and "3 ticks" in events[0][1], events
    events.clear()
    s.estop("operator pressed the button")
    s.estop("again")  # already latched: no second event
    assert events == [("ESTOPPED", "operator pressed the button")]
    assert not s.enable(True)
    assert events[-1][0] == "enable refused" and "ESTOPPED is latched" in events[-1][1]
    assert s.enable(False)
    assert events[-1] == ("acknowledged", "acknowledged ESTOPPED: operator pressed the button")
    events.clear()
    assert s.enable(True)
    assert events == [], "a plain enable is not an event"
    s.output(7 * T, np.array([1.5, 0.0]))  # beyond the default joint limit: latched by the tick
    assert [kind for kind, _ in events] == ["ESTOPPED"] and "joint limit" in events[0][1]
    s.output(8 * T, np.array([1.5, 0.0]))
    assert len(events) == 1, "a latched trip is reported once, not on every tick"
    s.fault("card unplugged")
    assert events[-1] == ("FAULT", "card unplugged")


def test_a_listener_may_call_back_into_the_layer():
    """on_event runs outside the layer's lock (the node reads the status in its log line)."""
    s = layer()
    seen = []
    s.on_event = lambda kind, reason: seen.append(s.status()["state"])
    s.estop("test")
    assert seen == ["ESTOPPED"]
