"""Discrete controllers (report 5.1, 5.2, 6).

Laws, saturation, anti-windup, bumpless reset, factories.
"""
import math

import numpy as np
import pytest

from pantograph_control.controllers import (CONTROLLER_NAMES, DEFAULT_LQ_BANDWIDTH, OBSERVER_NAMES,
                                            STICTION_DEFAULTS, Controller, PController,
                                            PVController, StateFeedbackController, make_controller)
from pantograph_control.joint_designs import DesignError, closed_loop_bandwidth
from pantograph_control.model import ServoModel

TS = 0.001
Z = np.zeros(2)


def test_names():
    assert CONTROLLER_NAMES == ("p", "pv", "state_feedback_place", "state_feedback_lq")
    assert OBSERVER_NAMES == ("derivative", "luenberger", "kalman")


def test_p_law_and_saturation():
    c = PController(10.0, TS)
    assert isinstance(c, Controller)
    u = c.compute((0.1, -0.5), Z, Z, (0.0, 0.0), Z)
    np.testing.assert_allclose(u, [1.0, -5.0])
    assert not c.saturated.any()
    u = c.compute((2.0, -0.05), Z, Z, (0.0, 0.0), Z)
    np.testing.assert_allclose(u, [10.0, -0.5])
    np.testing.assert_array_equal(c.saturated, [True, False])
    np.testing.assert_allclose(c.unsaturated, [20.0, -0.5])


def test_pv_law_and_feedforward():
    c = PVController(15.459, 0.5352, TS)
    u = c.compute((0.2, 0.0), (1.0, 1.0), (5.0, 5.0), (0.1, 0.0), (2.0, -1.0))
    np.testing.assert_allclose(u, [15.459 * 0.1 - 0.5352 * 2.0, 0.5352 * 1.0])
    m = ServoModel()
    f = PVController(15.459, 0.5352, TS, feedforward=True)
    u = f.compute((0.2, 0.0), (1.0, 1.0), (5.0, 5.0), (0.1, 0.0), (2.0, -1.0))
    uff = (m.time_constant * 5.0 + 1.0) / m.gain
    np.testing.assert_allclose(u, [15.459 * 0.1 + 0.5352 * (1.0 - 2.0) + uff, 0.5352 * 2.0 + uff])
    np.testing.assert_allclose(f.feedforward_voltage(np.array([1.0, 0.0]), np.array([0.0, 10.0])),
                               [1.0 / 1.53, 0.439 / 1.53])


def test_state_feedback_law_integral_mode():
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS)
    r, y, v = np.array([0.4, -0.4]), np.array([0.1, 0.0]), np.array([1.0, 0.5])
    u1 = c.compute(r, Z, Z, y, v).copy()
    np.testing.assert_allclose(u1, -19.25 * y - 0.6376 * v)  # xi = 0 at the first step
    np.testing.assert_allclose(c.integrator, TS * (r - y))
    u2 = c.compute(r, Z, Z, y, v)
    np.testing.assert_allclose(u2, u1 + 95.12 * TS * (r - y))


def test_state_feedback_error_mode_and_feedforward_need():
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS, reference_mode="error",
                                feedforward=True)
    u = c.compute((0.1, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert u[0] == pytest.approx(19.25 * 0.1 + 0.6376 * 1.0 + 1.0 / 1.53)
    with pytest.raises(DesignError, match="feedforward"):
        StateFeedbackController([19.25, 0.6376], -95.12, TS, feedforward=True)
    with pytest.raises(DesignError, match="reference_mode"):
        StateFeedbackController([19.25, 0.6376], -95.12, TS, reference_mode="magic")
    with pytest.raises(DesignError, match="ki"):
        StateFeedbackController([19.25, 0.6376], 0.0, TS)


def test_feedforward_removes_ramp_tracking_error():
    """Error mode + feed-forward on the nominal (delay-free) model tracks a ramp far better."""
    m = ServoModel(delay=0.0)
    dm = m.discretize(TS, computation_delay=False, plant_delay=False)

    def run(ff):
        c = StateFeedbackController([117.64, 2.7035], -1170.7, TS, m, reference_mode="error",
                                    feedforward=ff)
        x = np.zeros((2, 2))
        errs = []
        for k in range(1500):
            t = k * TS
            r = np.full(2, 0.5 * math.sin(2.0 * t))
            rv = np.full(2, 1.0 * math.cos(2.0 * t))
            ra = np.full(2, -2.0 * math.sin(2.0 * t))
            u = c.compute(r, rv, ra, x[0], x[1])
            x = dm.phi @ x + dm.gamma0 @ u.reshape(1, 2)
            errs.append(np.abs(r - x[0]).max())
        return max(errs[500:])
    assert run(True) < 0.2 * run(False)


def test_conditional_anti_windup_freezes_integrator_when_saturated():
    r, y = np.array([3.0, 0.001]), np.zeros(2)
    c = StateFeedbackController([117.64, 2.7035], -1170.7, TS, anti_windup="conditional")
    n = StateFeedbackController([117.64, 2.7035], -1170.7, TS, anti_windup="none")
    for _ in range(200):
        uc = c.compute(r, Z, Z, y, Z)
        n.compute(r, Z, Z, y, Z)
    assert uc[0] == 10.0 and c.saturated[0]
    # integral mode: u rises through the integrator until it saturates (10 V / 1170.7), then
    # freezes
    assert c.integrator[0] <= 10.0 / 1170.7 + TS * 3.0 + 1e-12
    assert n.integrator[0] == pytest.approx(200 * TS * 3.0)
    # the unsaturated joint integrates normally in both
    assert c.integrator[1] == pytest.approx(n.integrator[1])
    # leaving saturation: the error sign reverses -> integration resumes even if still saturated
    c2 = StateFeedbackController([117.64, 2.7035], -1170.7, TS)
    c2.integrator[:] = [0.05, 0.0]  # -Ki xi = +58 V: saturated positive
    c2.compute((0.0, 0.0), Z, Z, (0.01, 0.0), Z)  # error negative: integration reduces u
    assert c2.saturated[0] and c2.integrator[0] < 0.05


def test_back_calculation_bounds_the_integrator():
    r, y = np.array([3.0, 0.0]), np.zeros(2)
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS, anti_windup="back_calculation",
                                back_calculation_gain=50.0)
    n = StateFeedbackController([19.25, 0.6376], -95.12, TS, anti_windup="none")
    for _ in range(3000):
        c.compute(r, Z, Z, y, Z)
        n.compute(r, Z, Z, y, Z)
    assert abs(c.integrator[0]) < 0.2 * abs(n.integrator[0])
    # equilibrium of back-calculation: e = kb (u_sat - u) / Ki
    u_unsat = -19.25 * 0.0 + 95.12 * c.integrator[0]
    assert 3.0 == pytest.approx(50.0 * (10.0 - u_unsat) / -95.12, rel=0.02)


def test_bumpless_reset_state_feedback():
    c = StateFeedbackController([117.64, 2.7035], -1170.7, TS)
    c.reset((0.2, -0.1), (0.5, 0.0), last_command=(2.5, -1.0))
    u = c.compute((0.4, -0.4), Z, Z, (0.2, -0.1), (0.5, 0.0)).copy()
    np.testing.assert_allclose(u, [2.5, -1.0], atol=1e-12)
    u2 = c.compute((0.4, -0.4), Z, Z, (0.2005, -0.1005), (0.5, -0.5))
    assert np.abs(u2 - u).max() < 2.0  # continues smoothly from there (no jump to the fresh law)


@pytest.mark.parametrize("make", [lambda: PController(10.0, TS),
                                  lambda: PVController(15.46, 0.535, TS)])
def test_bumpless_reset_without_integrator_decays(make):
    c = make()
    c.reset((0.0, 0.0), Z, last_command=(3.0, -3.0))
    u0 = c.compute((0.1, 0.1), Z, Z, (0.0, 0.0), Z).copy()
    np.testing.assert_allclose(u0, [3.0, -3.0], atol=1e-12)
    law = 10.0 * 0.1 if isinstance(c, PController) else 15.46 * 0.1
    for _ in range(int(5 * c.bumpless_time_constant / TS)):
        u = c.compute((0.1, 0.1), Z, Z, (0.0, 0.0), Z)
    np.testing.assert_allclose(u, [law, law], atol=0.01 * (3.0 + law))


def test_dead_zone_compensation():
    c = PController(10.0, TS, dead_zone=0.25, dead_zone_threshold=math.radians(0.5))
    u = c.compute((0.1, -0.1), Z, Z, (0.0, 0.0), Z)
    np.testing.assert_allclose(u, [1.25, -1.25])
    u = c.compute((0.005, -0.005), Z, Z, (0.0, 0.0), Z)  # 0.29 deg < threshold
    np.testing.assert_allclose(u, [0.05, -0.05])
    with pytest.raises(DesignError):
        PController(10.0, TS, dead_zone=11.0)


def test_bad_input_raises_and_changes_nothing():
    c = StateFeedbackController([19.25, 0.6376], -95.12, TS)
    c.compute((0.1, 0.1), Z, Z, (0.0, 0.0), Z)
    xi = c.integrator.copy()
    last = c.last_command.copy()
    for bad in ((np.nan, 0.0), (0.0,), (1.0, 2.0, 3.0)):
        with pytest.raises(ValueError):
            c.compute(bad, Z, Z, (0.0, 0.0), Z)
        with pytest.raises(ValueError):
            c.compute((0.1, 0.1), Z, Z, bad, Z)
    with pytest.raises(ValueError):
        c.reset((0.0, 0.0), Z, (np.inf, 0.0))
    np.testing.assert_array_equal(c.integrator, xi)
    np.testing.assert_array_equal(c.last_command, last)


def test_factory_defaults_follow_the_report():
    d = make_controller("state_feedback_place", {}, observer="derivative")
    np.testing.assert_allclose(d.kx[0], [19.2529, 0.6376], atol=1e-4)
    lu = make_controller("state_feedback_place", {}, observer="luenberger")
    np.testing.assert_allclose(lu.ki, [-1170.667, -1170.667], atol=1e-3)
    for obs in OBSERVER_NAMES:
        lq = make_controller("state_feedback_lq", {}, observer=obs)
        assert closed_loop_bandwidth(lq.kx[0],
                                     lq.ki[0]) == pytest.approx(DEFAULT_LQ_BANDWIDTH[obs],
                                                                rel=1e-6)
        assert lq.name == "state_feedback_lq"
    plain = make_controller("state_feedback_lq", {"bandwidth": 0, "r": 10.0})
    np.testing.assert_allclose(plain.kx[0], [0.76015, 0.10192], atol=1e-5)
    pv = make_controller("pv", {})
    np.testing.assert_allclose(pv.kp, 15.459, atol=1e-3)
    assert pv.dead_zone == STICTION_DEFAULTS["dead_zone"]
    bare = make_controller("pv", {"kp": 15.5, "kv": 0.535, "dead_zone": 0.0})
    assert bare.dead_zone == 0.0 and bare.kp[0] == 15.5
    sf = make_controller("state_feedback_place", {"kx": [19.25, 0.6376], "ki": -95.12},
                         observer="derivative")
    assert sf.integrator_deadband == STICTION_DEFAULTS["integrator_deadband"]
    p = make_controller("p", {"kp": [3.0, 10.0]}, model=(ServoModel(), ServoModel(gain=1.54)))
    np.testing.assert_allclose(p.kp, [3.0, 10.0])


@pytest.mark.parametrize("name, params, msg", [
    ("magic", {}, "unknown controller"),
    ("pv", {"kq": 1.0}, "unknown pv controller parameter"),
    ("pv", {"kp": 15.0}, "both kp and kv"),
    ("pv", {"kp": 15.0, "kv": 0.5, "peak_time": 0.3}, "not both"),
    ("pv", {"peak_time": -0.3}, "peak_time"),
    ("pv", {"overshoot": 0.0}, "overshoot"),
    ("p", {"kp": -1.0}, "kp"),
    ("state_feedback_place", {"poles": (-13, -15)}, "expected 3"),
    ("state_feedback_place", {"poles": (-13, -15, 4)}, "negative real"),
    ("state_feedback_place", {"kx": [19.0, 0.6]}, "both kx and ki"),
    ("state_feedback_place", {"kx": [19.0, 0.6], "ki": 95.0}, "unstable"),
    ("state_feedback_lq", {"r": -1.0}, "R"),
    ("state_feedback_lq", {"alpha": 2.0, "bandwidth": 5.0}, "alpha or bandwidth"),
    ("state_feedback_lq", {"anti_windup": "sometimes"}, "anti_windup"),
    ("state_feedback_lq", {"voltage_limit": -1.0}, "voltage_limit"),
])
def test_factory_refuses(name, params, msg):
    with pytest.raises(DesignError, match=msg):
        make_controller(name, params)


def test_factory_refuses_designs_unstable_at_the_rate():
    # (-17, -40, -60) is fine at 1 kHz, unstable sampled at 20 Hz with the loop delays
    make_controller("state_feedback_place", {"poles": (-17, -40, -60)}, rate=1000.0)
    with pytest.raises(DesignError, match="unstable at 20 Hz"):
        make_controller("state_feedback_place", {"poles": (-17, -40, -60)}, rate=20.0)
    c = make_controller("state_feedback_place", {"poles": (-17, -40, -60),
                                                 "check_discrete": False}, rate=20.0)
    assert c.ts == pytest.approx(0.05)
    with pytest.raises(DesignError, match="rate"):
        make_controller("p", {}, rate=-5.0)
    with pytest.raises(DesignError, match="unknown observer"):
        make_controller("state_feedback_lq", {}, observer="magic")


@pytest.mark.parametrize("reference_code", [False, True], ids=["kernel", "python"])
def test_friction_compensation_breaks_away_in_the_direction_the_reference_moves(reference_code):
    """While the reference moves, the friction compensation breaks away in its direction.

    It has the sign of the reference's velocity when the command acts and the curve's magnitude at
    the estimated velocity: a joint at rest gets the full static friction (break-away at a velocity
    reversal, where the curve at rest gives 0 V); at a set point (reference velocity 0) it is the
    curve at the estimated velocity, as before.
    """
    from pantograph_control.controllers import TRACKING_DIRECTION_SMOOTHING
    from pantograph_control.friction import FrictionCompensation

    m = ServoModel()
    fr = FrictionCompensation()
    c = make_controller("state_feedback_lq", {"dead_zone": 0.0, "feedforward": True,
                                              "reference_mode": "error"},
                        m, 1000.0, observer="kalman")
    if reference_code:
        c.use_reference()
    c.reset((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    zero = (0.0, 0.0)
    # joint A at rest, its reference just reversed to +0.01 rad/s; joint B at rest, reference -0.05
    c.compute(zero, (0.01, -0.05), zero, zero, zero)
    assert c.friction_voltage.tolist() == pytest.approx([fr.static_v, -fr.static_v])
    assert fr.voltage_at(0.0) == 0.0  # what the curve at the estimated velocity gave
    # within the smoothing of the direction: a share of it; moving joints: the curve's magnitude
    # there
    c.compute(zero, (0.5 * TRACKING_DIRECTION_SMOOTHING, 0.03), zero, zero, (0.04, -0.03))
    assert c.friction_voltage[0] == pytest.approx(0.5 * abs(fr.voltage_at(0.04)))
    assert c.friction_voltage[1] == pytest.approx(abs(fr.voltage_at(0.03)))  # the reference's sign
    # a set point: the curve at the estimated velocity carried over the lead (0 V at rest)
    c.compute(zero, zero, zero, zero, (0.04, 0.0))
    assert c.friction_voltage.tolist() == pytest.approx([fr.voltage_at(0.04), 0.0])


def test_integrator_deadband_holds_a_set_point_and_follows_the_observer_default_while_tracking():
    """The integrator deadband holds a set point and follows the observer default while tracking.

    The deadband (0.3 deg, STICTION_DEFAULTS) holds at a set point; while the reference moves it is
    ``integrator_deadband_tracking``: 0 with the Luenberger and Kalman observers (the error is
    integrated in full along a path), the deadband itself with the derivative observer.
    """
    from pantograph_control.controllers import STICTION_DEFAULTS

    small = 0.5 * STICTION_DEFAULTS["integrator_deadband"]
    zero = (0.0, 0.0)
    for observer, integrates in (("luenberger", True), ("kalman", True), ("derivative", False)):
        c = make_controller("state_feedback_lq", {"feedforward": True, "reference_mode": "error"},
                            ServoModel(), 1000.0, observer=observer)
        assert c.integrator_deadband == pytest.approx(STICTION_DEFAULTS["integrator_deadband"])
        c.reset(zero, zero, zero)
        c.compute((small, small), zero, zero, zero, zero)  # (bumpless first tick)
        held = c.integrator.copy()
        c.compute((small, small), zero, zero, zero, zero)  # a set point: held on both joints
        assert c.integrator.tolist() == held.tolist()
        c.compute((small, small), (0.1, 0.0), zero, zero, zero)  # joint A's reference moves
        assert bool(c.integrator[0] > held[0]) is integrates
        assert c.integrator[1] == held[1]
    c = make_controller("state_feedback_lq", {"integrator_deadband_tracking": 0.01},
                        ServoModel(), 1000.0)
    assert c.integrator_deadband_tracking == 0.01
    with pytest.raises(DesignError, match="integrator_deadband_tracking"):
        make_controller("state_feedback_lq", {"integrator_deadband_tracking": -1.0},
                        ServoModel(), 1000.0)


def test_feedforward_leads_the_reference_and_adds_the_friction_at_the_estimated_velocity():
    """Feed-forward leads the reference and adds the friction at the estimated velocity.

    u_ff = (tau a + v + a lead) / K (the reference velocity when the command acts: one tick of
    computation plus the plant delay), plus the friction curve at the estimated velocity carried
    over the lead (friction.FrictionCompensation, the MPC's).
    """
    from pantograph_control.friction import FrictionCompensation

    m = ServoModel()
    lead = 0.001 + m.delay
    c = make_controller("state_feedback_lq", {"feedforward": True, "reference_mode": "error",
                                              "dead_zone": 0.0},
                        m, 1000.0, observer="kalman")
    assert c.feedforward_lead.tolist() == pytest.approx([lead, lead])
    assert c.friction == FrictionCompensation()  # the simulator's curve by default
    c.reset((0.0, 0.0), (0.05, -0.05), (0.0, 0.0))
    # (bumpless first tick)
    c.compute((0.0, 0.0), (0.05, -0.05), (2.0, 2.0), (0.0, 0.0), (0.05, -0.05))
    u = c.compute((0.0, 0.0), (0.05, -0.05), (2.0, 2.0), (0.0, 0.0), (0.05, -0.05)).copy()
    xi = c.integrator.copy()
    w = np.array([0.05, -0.05]) + 2.0 * lead
    expected_ff = (m.time_constant * 2.0 + w) / m.gain + FrictionCompensation().voltage(w)
    law = -c.ki * xi  # (no position or velocity error)
    np.testing.assert_allclose(u - law, expected_ff, atol=1e-9)
    np.testing.assert_allclose(c.friction_voltage, FrictionCompensation().voltage(w))
    # off: without feed-forward, with friction_static 0, for P / PV and with the derivative
    # observer
    assert make_controller("state_feedback_lq", {"feedforward": False}, m, 1000.0,
                           observer="kalman").friction is None
    assert make_controller("state_feedback_lq", {"feedforward": True, "reference_mode": "error",
                                                 "friction_static": 0.0}, m,
                           1000.0).friction is None
    assert make_controller("pv", {"feedforward": True}, m, 1000.0).friction is None
    assert make_controller("state_feedback_place", {"feedforward": True,
                                                    "reference_mode": "error"}, m, 1000.0,
                           observer="derivative").friction is None
    with pytest.raises(DesignError, match="coulomb_v"):
        make_controller("state_feedback_lq", {"friction_static": 0.1,
                                              "friction_coulomb": 0.2}, m, 1000.0)
    with pytest.raises(DesignError, match="feedforward_lead"):
        make_controller("state_feedback_lq", {"feedforward_lead": -0.01}, m, 1000.0)
