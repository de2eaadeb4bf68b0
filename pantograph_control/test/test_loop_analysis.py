"""Analysis numbers of report 4.5 and 5.4.2 (DESIGN section 5)."""
import math

import numpy as np
import pytest

from pantograph_control import loop_analysis as analysis
from pantograph_control.model import NOMINAL_MODEL, ServoModel


def test_margins_of_the_identified_model():
    m = analysis.margins(ServoModel().tf())
    assert round(m.phase_margin, 2) == 86.17
    assert m.w_phase_margin == pytest.approx(1.53, abs=0.005)
    assert math.isinf(m.gain_margin)
    # nominal tau 0.043 (report 4.5.1): 86.24 deg
    assert analysis.margins(NOMINAL_MODEL.tf()).phase_margin == pytest.approx(86.24, abs=0.05)


def test_margins_of_the_pade_form():
    m = analysis.margins(ServoModel().pade_tf(1))
    assert m.phase_margin == pytest.approx(85.292, abs=0.05)
    assert m.gain_margin == pytest.approx(68.88, abs=0.005)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(68.88), abs=0.01)
    assert m.w_phase_margin == pytest.approx(1.53, abs=0.005)


def test_parameter_sweep_worst_case():
    r = analysis.sensitivity_sweep(ServoModel())
    assert r.n_cases == 7 ** 3
    assert r.min_phase_margin == pytest.approx(82.67, abs=0.1)
    assert round(r.min_gain_margin, 2) == 44.08
    assert r.phase_margin_factors == (1.25, 1.25, 1.25)
    assert r.gain_margin_factors == (1.25, 1.25, 1.25)
    with pytest.raises(ValueError):
        analysis.sensitivity_sweep(ServoModel(), factors=[1.0, -0.5])


def test_sweep_factors_matter():
    narrow = analysis.sensitivity_sweep(ServoModel(), factors=[0.95, 1.0, 1.05])
    assert narrow.min_phase_margin > 82.67 + 1.0
    assert narrow.min_gain_margin > 44.08 + 5.0


def test_pv_sensitivity_functions_report_5_4_2():
    # printed gains Kp 15.5, Kv 0.535 give the report's D(s) and F(s)
    loop = analysis.pv_open_loop(ServoModel(), 15.5, 0.535)
    s, t = analysis.sensitivity_functions(loop)
    # D(s) = (s^2 + 41.42 s) / (s^2 + 41.42 s + 540.2)
    den = np.asarray(s.den[0][0], float)
    den = den / den[0]
    np.testing.assert_allclose(den, [1.0, 41.42, 540.2], rtol=5e-4)
    assert analysis.gain_at(s, 0.5) == pytest.approx(0.04, abs=0.003)
    assert analysis.gain_at(t, 50.0) == pytest.approx(0.18, abs=0.01)
    g = analysis.gain_at(t, [0.1, 50.0, 500.0])
    assert g.shape == (3,) and g[0] > 0.99 and g[2] < g[1]


def test_closed_loop_poles_sorted_and_stable():
    p = analysis.closed_loop_poles(10.0 * ServoModel().tf())
    assert p.shape == (2,)
    assert np.all(p.real < 0)
    assert p[0].imag <= p[1].imag


def test_state_feedback_loop_full_state_matches_return_difference():
    """Full-state loop at the plant input: 1 + L(s) = det(sI - A_cl) / det(sI - A_ol).

    A augmented with the integrator.
    """
    m = ServoModel()
    kx, ki = np.array([19.2529, 0.6376]), -95.1167
    loop = analysis.state_feedback_open_loop(m, kx, ki)
    aa, ba = m.augmented_matrices()
    acl = aa - ba @ np.array([[kx[0], kx[1], ki]])
    for s in (1j, 5 + 2j, 20j):
        ratio = np.linalg.det(s * np.eye(3) - acl) / np.linalg.det(s * np.eye(3) - aa)
        assert 1 + loop(s) == pytest.approx(ratio, rel=1e-6)


def test_observer_loop_has_controller_and_observer_poles():
    """Separation principle: the closed loop with a Luenberger observer.

    Its poles are the controller poles and the observer poles.
    """
    m = ServoModel()
    kx, ki = np.array([117.6405, 2.7035]), -1170.667
    lg = np.array([477.22, 29129.4])
    loop = analysis.state_feedback_open_loop(m, kx, ki, observer_gain=lg)
    p = np.sort_complex(analysis.closed_loop_poles(loop))
    expect = np.sort_complex(np.array([-17, -40, -60, -400, -100], complex))
    np.testing.assert_allclose(p, expect, rtol=1e-3, atol=1e-2)


def test_discrete_closed_loop_poles():
    m = ServoModel()
    # PV at 1 kHz with the 11 ms loop delay: stable
    z = analysis.discrete_closed_loop_poles(m, 0.001, [15.459, 0.5352])
    assert np.all(np.abs(z) < 1)
    assert z.size == 13
    # the same gains sampled at 20 Hz (the MPC rate) with the delays: unstable
    z2 = analysis.discrete_closed_loop_poles(m, 0.05, [117.64, 2.7035], -1170.667)
    assert np.max(np.abs(z2)) > 1


def test_derivative_filter_validation():
    with pytest.raises(ValueError):
        analysis.derivative_filter_tf(0.0)
    with pytest.raises(ValueError):
        analysis.derivative_filter_tf(50.0, -1.0)
    h = analysis.derivative_filter_tf(50.0, 0.9)
    # a derivative at low frequency
    assert h(0.5j) == pytest.approx(0.5j, rel=0.02)


def test_analyse_model_summary():
    a = analysis.analyse_model(ServoModel(), sweep=False)
    assert a.pole == pytest.approx(-22.78, abs=0.005)
    assert a.pade_num == pytest.approx((-1.53, 306.0))
    assert a.sweep is None
