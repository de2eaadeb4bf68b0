"""ServoModel: transfer function, state space, Pade and discretisation (report 4.3, 4.5, 6)."""
import math

import control as ct
import numpy as np
import pytest
import scipy.integrate

from pantograph_common.model import split_delay
from pantograph_common.report import SRV02Datasheet
from pantograph_control.model import IDENTIFIED_MODEL, NOMINAL_MODEL, ServoModel, delayed_zoh


def test_defaults_are_the_identified_model():
    m = ServoModel()
    assert (m.gain, m.time_constant, m.delay) == (1.53, 0.0439, 0.01)
    assert IDENTIFIED_MODEL == m
    assert m.pole == pytest.approx(-22.779, abs=1e-3)


@pytest.mark.parametrize("kw", [dict(gain=0), dict(gain=-1), dict(time_constant=0),
                                dict(delay=-0.1),
                                dict(gain=float("nan")), dict(time_constant=float("inf")),
                                dict(gain="x")])
def test_validation(kw):
    with pytest.raises(ValueError):
        ServoModel(**kw)


def test_srv02_nominal_model():
    p = SRV02Datasheet()
    assert p.a_m == pytest.approx(0.1284, abs=5e-5)
    assert p.b_tot == pytest.approx(0.084, abs=5e-4)
    m = ServoModel.from_datasheet(p)
    assert m.gain == pytest.approx(1.53, abs=5e-3)
    assert m.time_constant == pytest.approx(0.043, abs=5e-4)
    assert NOMINAL_MODEL.pole == pytest.approx(-23.256, abs=1e-3)


def test_pade_form_matches_report():
    g = ServoModel().pade_tf(1)
    num = np.asarray(g.num[0][0], float)
    den = np.asarray(g.den[0][0], float)
    # (-1.53 s + 306) / (0.0439 s^3 + 9.78 s^2 + 200 s), up to a common factor
    scale = den[0] / 0.0439
    np.testing.assert_allclose(num / scale, [-1.53, 306.0], rtol=1e-12)
    np.testing.assert_allclose(den / scale, [0.0439, 9.78, 200.0, 0.0], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError):
        ServoModel().pade(0)


def test_state_space_matches_transfer_function():
    m = ServoModel()
    a, b, c, d = m.matrices()
    np.testing.assert_allclose(a, [[0, 1], [0, -1 / 0.0439]])
    np.testing.assert_allclose(b, [[0], [1.53 / 0.0439]])
    w = np.array([0.3, 3.0, 30.0])
    np.testing.assert_allclose(m.state_space()(1j * w).ravel(), m.tf()(1j * w).ravel(), rtol=1e-10)
    aa, ba = m.augmented_matrices()
    assert aa.shape == (3, 3) and aa[2, 0] == -1.0 and ba[2, 0] == 0.0


def test_mimo_is_diagonal():
    h = ServoModel().mimo_tf()
    r = h(2j)
    assert abs(r[0, 1]) == 0 and abs(r[1, 0]) == 0
    assert r[0, 0] == pytest.approx(ServoModel().tf()(2j))


def test_delay_split():
    assert split_delay(0.011, 0.001) == (11, 0.0)
    assert split_delay(0.015, 0.005) == (3, 0.0)  # 2.9999999999999996 samples
    n, f = split_delay(0.0115, 0.001)
    assert n == 11 and f == pytest.approx(0.5)


def test_discretize_without_delay_equals_c2d():
    m = ServoModel()
    dm = m.discretize(0.001, computation_delay=False, plant_delay=False)
    ref = ct.c2d(m.state_space(), 0.001, "zoh")
    np.testing.assert_allclose(dm.phi, ref.A, rtol=1e-12)
    np.testing.assert_allclose(dm.gamma0, ref.B, rtol=1e-10)
    assert dm.n_delay == 0 and not dm.fractional


@pytest.mark.parametrize("delay", [0.01, 0.0123])
def test_delayed_zoh_matches_continuous_simulation(delay):
    """x[k+1] = Phi x + G0 u[k-n] + G1 u[k-n-1] against an ODE solution with u(t - delay)."""
    m = ServoModel(delay=delay)
    ts = 0.002
    a, b, _, _ = m.matrices()
    dm = delayed_zoh(a, b, ts, delay)
    rng = np.random.default_rng(1)
    u = rng.uniform(-2, 2, 40)

    def u_of(t):
        k = math.floor((t - delay) / ts + 1e-12)
        return u[k] if 0 <= k < u.size else 0.0

    x = np.zeros(2)
    xs = [x.copy()]
    for k in range(30):
        u0 = u[k - dm.n_delay] if k - dm.n_delay >= 0 else 0.0
        u1 = u[k - dm.n_delay - 1] if k - dm.n_delay - 1 >= 0 else 0.0
        x = dm.phi @ x + dm.gamma0[:, 0] * u0 + dm.gamma1[:, 0] * u1
        xs.append(x.copy())
    # reference: integrate piecewise on a fine grid with the delayed input
    xr = np.zeros(2)
    for k in range(30):
        t0, t1 = k * ts, (k + 1) * ts
        cuts = sorted({t0, t1, *(c for c in (delay + j * ts for j in range(40)) if t0 < c < t1)})
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            uu = u_of(0.5 * (s0 + s1))
            sol = scipy.integrate.solve_ivp(lambda t, x: a @ x + b[:, 0] * uu, (s0, s1), xr,
                                            rtol=1e-11, atol=1e-13)
            xr = sol.y[:, -1]
        np.testing.assert_allclose(xs[k + 1], xr, rtol=1e-6, atol=1e-10)


def test_discrete_ss_delay_states_give_the_loop_delay():
    """Impulse of the command at tick 0 reaches theta after 1 + 10 samples.

    1 sample of computation delay, 10 of plant delay.
    """
    m = ServoModel()
    sys = m.discrete_ss(0.001)
    assert sys.nstates == 2 + 11
    _, y = ct.impulse_response(sys, T=np.arange(20) * 0.001)
    y = np.ravel(y)
    assert np.all(y[:12] == 0.0)
    assert y[12] > 0
    # fractional total delay adds one state and splits the input
    sys2 = ServoModel(delay=0.0105).discrete_ss(0.001)
    assert sys2.nstates == 2 + 12
    no = m.discrete_ss(0.001, computation_delay=False, plant_delay=False)
    assert no.nstates == 2
