"""Motor parameters from the report (4.1-4.3, Tables 1-3) and the linear model (4.5)."""

import math

import control
import numpy as np
import pytest
import scipy.linalg

from pantograph_common import report as report_data
from pantograph_common.model import JointModel, zoh
from pantograph_common.report import SRV02Datasheet
from pantograph_sim import (
    TAU_REDUCTION_AT_LIMIT,
    MotorParameters,
    PlantConfig,
    identified_motor_parameters,
    nominal_motor_parameters,
)
from pantograph_sim.motor import phi12


def test_nominal_model_from_srv02_datasheet_reproduces_report_4_1():
    ds = SRV02Datasheet()
    assert ds.a_m == pytest.approx(0.1284, abs=5e-5)
    assert ds.b_tot == pytest.approx(0.084, abs=5e-4)
    assert ds.gain == pytest.approx(1.53, abs=5e-3)
    assert ds.time_constant == pytest.approx(0.043, abs=5e-4)
    nom = nominal_motor_parameters()
    assert nom.gain == ds.gain and nom.time_constant == ds.time_constant
    # The nominal model is the linear K/(s(tau s+1)): no delay, no friction (4.1).
    assert nom.delay == 0.0 and nom.dead_zone == 0.0


def test_nominal_gain_with_maximum_variations_is_1_42():
    # 4.1: eta_g +10 %, k_t +12 %, eta_m +5 %, R_m +12 %, k_m +12 % give K = 0.432/0.304 = 1.42.
    ds = SRV02Datasheet(gearbox_efficiency=0.9 * 1.1, torque_constant=7.68e-3 * 1.12,
                        motor_efficiency=0.69 * 1.05, armature_resistance=2.6 * 1.12,
                        back_emf_constant=7.68e-3 * 1.12)
    assert ds.a_m * ds.armature_resistance == pytest.approx(0.432, abs=1e-3)
    assert ds.b_tot * ds.armature_resistance == pytest.approx(0.304, abs=1e-3)
    assert ds.gain == pytest.approx(1.42, abs=5e-3)


@pytest.mark.parametrize("motor,table", [("a", report_data.TABLE_1_MOTOR_A),
                                         ("b", report_data.TABLE_2_MOTOR_B)])
def test_identified_parameters_are_the_table_averages(motor, table):
    p = identified_motor_parameters(motor)
    k, tau, d = (np.mean([row[i] for row in table]) for i in (1, 2, 3))
    assert p.gain == pytest.approx(k, abs=1e-3)
    assert p.time_constant == pytest.approx(tau, abs=1e-4)
    assert p.delay == pytest.approx(d)
    assert p.dead_zone == 0.25 and p.voltage_limit == 10.0


def test_final_model_is_the_default_and_motors_named_variously():
    assert identified_motor_parameters("final") == MotorParameters()
    assert identified_motor_parameters("servo_b") == identified_motor_parameters("B")
    m = MotorParameters()
    assert (m.gain, m.time_constant, m.delay, m.dead_zone) == (1.53, 0.0439, 0.01, 0.25)
    cfg = PlantConfig()
    assert cfg.motor_a == m and cfg.motor_b == m
    assert cfg.quantise and cfg.encoder_counts == 4096
    with pytest.raises(ValueError, match="motor"):
        identified_motor_parameters("c")


def test_table_3_fit_gives_the_tau_reduction():
    s, ratio = [], []
    for tha, thb, motor, _, _, tau, _ in report_data.TABLE_3_LIMIT_CONFIGURATIONS:
        tau0 = report_data.IDENTIFIED_A[1] if motor == "a" else report_data.IDENTIFIED_B[1]
        s.append(min(1.0, (tha ** 2 + thb ** 2) / 45.0 ** 2))
        ratio.append(tau / tau0)
    s, ratio = np.array(s), np.array(ratio)
    r = float(np.sum(s * (1 - ratio)) / np.sum(s * s))  # least squares of 1 - ratio = r s
    assert TAU_REDUCTION_AT_LIMIT == pytest.approx(r, abs=1e-3)
    assert 0.10 < r < 0.20  # "about -15 %"


@pytest.mark.parametrize("kwargs,word", [
    (dict(gain=0.0), "gain"), (dict(gain=float("nan")), "gain"),
    (dict(time_constant=-0.01), "time_constant"), (dict(delay=-1e-3), "delay"),
    (dict(delay=float("inf")), "delay"), (dict(dead_zone=-0.1), "dead_zone"),
    (dict(voltage_limit=0.0), "voltage_limit"), (dict(asymmetry=1.0), "asymmetry"),
    (dict(coulomb_voltage=0.3), "coulomb_voltage"), (dict(stribeck_velocity=-1.0), "stribeck"),
    (dict(gain="1.5"), "gain"), (dict(delay=True), "delay"),
])
def test_motor_parameters_validation(kwargs, word):
    with pytest.raises(ValueError, match=word):
        MotorParameters(**kwargs)


def test_zoh_matrices_match_python_control_and_closed_form():
    for dt in (1e-4, 1e-3, 2e-3, 0.05, 0.3):
        phi, gam = zoh(*JointModel(1.53, 0.0439).continuous(), dt)
        gam = gam[:, 0]
        sysd = control.c2d(control.ss([[0, 1], [0, -1 / 0.0439]], [[0], [1.53 / 0.0439]],
                                      np.eye(2), np.zeros((2, 1))), dt, "zoh")
        np.testing.assert_allclose(phi, sysd.A, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(gam, sysd.B[:, 0], rtol=1e-12, atol=1e-18)
        # The closed form used inside steps (phi1, phi2 of a = -1/tau) equals the expm.
        p1, p2 = phi12(-1 / 0.0439, dt)
        assert 1 - p1 / 0.0439 == pytest.approx(phi[1, 1], rel=1e-12)
        assert 1.53 * p2 / 0.0439 == pytest.approx(gam[0], rel=1e-11)
    # phi12 near a t = 0 (series branch) and for growing exponentials (Stribeck branch).
    for a, t in ((1e-7, 1e-3), (-0.5, 1e-3), (150.0, 2e-3), (-300.0, 0.01)):
        # expm of [[a, 1, 0], [0, 0, 1], [0, 0, 0]] t holds phi1 and phi2 in its first row.
        e = scipy.linalg.expm(np.array([[a, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]) * t)
        p1, p2 = phi12(a, t)
        assert p1 == pytest.approx(e[0, 1], rel=1e-12)
        assert p2 == pytest.approx(e[0, 2], rel=1e-10)


def test_transfer_function_and_margins_report_4_5():
    m = MotorParameters()
    g = m.transfer_function()
    poles = np.sort(np.real(control.poles(g)))
    assert poles[0] == pytest.approx(-22.78, abs=0.01) and poles[1] == pytest.approx(0.0, abs=1e-9)
    gm, pm, _, wpm = control.margin(g)
    assert pm == pytest.approx(86.17, abs=0.01) and wpm == pytest.approx(1.53, abs=0.01)
    assert math.isinf(gm)
    gp = m.transfer_function(with_delay=True)
    num = np.ravel(gp.num[0][0]) / np.ravel(gp.den[0][0])[0] * 0.0439
    den = np.ravel(gp.den[0][0]) / np.ravel(gp.den[0][0])[0] * 0.0439
    np.testing.assert_allclose(num, [-1.53, 306.0], rtol=1e-3)
    np.testing.assert_allclose(den, [0.0439, 9.78, 200.0, 0.0], rtol=1e-3, atol=1e-12)
    gm, pm, _, _ = control.margin(gp)
    assert pm == pytest.approx(85.29, abs=0.01) and gm == pytest.approx(68.88, abs=0.05)
