"""The light design path (design_numerics, no python-control) against python-control.

The controller node designs with :mod:`pantograph_control.design_numerics` (numpy + scipy.linalg)
so that it does not load python-control / matplotlib / scipy.signal / scipy.optimize
(BENCHMARKS.md, memory target).  Here every light function is compared with python-control (and
scipy.optimize for the root search): gains to 1e-9 relative, margins to 1e-6, over the report's
designs and seeded random stable and unstable cases.
"""
import math

import control as ct
import numpy as np
import pytest
import scipy.optimize

from pantograph_control import joint_designs as design
from pantograph_control import loop_analysis as analysis
from pantograph_control import state_feedback_design
from pantograph_control import design_numerics as ld
from pantograph_control.controllers import (DEFAULT_LQ_BANDWIDTH, DEFAULT_LQ_R,
                                            DEFAULT_STATE_FEEDBACK_POLES,
                                            OBSERVER_NAMES)
from pantograph_control.joint_designs import DesignError
from pantograph_common.model import zoh
from pantograph_control.model import IDENTIFIED_MODEL, NOMINAL_MODEL, ServoModel

GAIN_RTOL = 1e-9
MARGIN_RTOL = 1e-6

MODELS = [IDENTIFIED_MODEL, NOMINAL_MODEL, ServoModel(1.2, 0.06, 0.004),
          ServoModel(2.0, 0.03, 0.02)]
REPORT_POLES = [(-13.0, -15.0, -17.0), (-17.0, -40.0, -60.0),
                (-20.0, complex(-20, 8), complex(-20, -8))]


def _random_models(n, seed):
    rng = np.random.default_rng(seed)
    return [ServoModel(float(rng.uniform(0.5, 3.0)), float(rng.uniform(0.01, 0.2)),
                       float(rng.uniform(0.0, 0.02)))
            for _ in range(n)]


def _random_poles(rng, n):
    """N stable poles, a conjugate pair in about half of the cases (distinct: place needs it)."""
    if n >= 2 and rng.random() < 0.5:
        re, im = -rng.uniform(1.0, 80.0), rng.uniform(0.5, 30.0)
        rest = list(-rng.uniform(1.0, 80.0, n - 2))
        return rest + [complex(re, im), complex(re, -im)]
    return list(-np.sort(rng.uniform(1.0, 100.0, n)) - np.arange(n))


def _assert_margins(light: analysis.Margins, ref: analysis.Margins):
    for name in ("gain_margin", "phase_margin", "w_gain_margin", "w_phase_margin"):
        a, b = getattr(light, name), getattr(ref, name)
        if math.isinf(b) or math.isnan(b):
            assert (math.isinf(a) and a == b) if math.isinf(b) else math.isnan(a), (name, a, b)
        else:
            assert a == pytest.approx(b, rel=MARGIN_RTOL, abs=1e-9), (name, a, b)


# ------------------------------------------------------------------ pole placement
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("poles", REPORT_POLES)
def test_acker_and_place_equal_python_control_on_report_designs(model, poles):
    aa, ba = model.augmented_matrices()
    np.testing.assert_allclose(ld.acker(aa, ba, poles), np.atleast_2d(ct.acker(aa, ba, poles)),
                               rtol=GAIN_RTOL)
    np.testing.assert_allclose(ld.place(aa, ba, poles), ct.place(aa, ba, poles), rtol=GAIN_RTOL)
    d = design.design_state_feedback_place(poles, model, method="acker")
    k = np.asarray(ct.acker(aa, ba, poles), dtype=float).ravel()
    np.testing.assert_allclose([*d.kx, d.ki], k, rtol=GAIN_RTOL)


def test_acker_and_place_equal_python_control_on_random_systems():
    """Random (A, B) with one input, stable and unstable open loops, 2-4 states."""
    rng = np.random.default_rng(8)
    unstable = 0
    for _ in range(60):
        n = int(rng.integers(2, 5))
        a = rng.normal(0.0, 3.0, (n, n))
        b = rng.normal(0.0, 1.0, (n, 1))
        unstable += bool(np.any(np.linalg.eigvals(a).real > 0))
        poles = _random_poles(rng, n)
        np.testing.assert_allclose(ld.acker(a, b, poles), np.atleast_2d(ct.acker(a, b, poles)),
                                   rtol=GAIN_RTOL, atol=1e-12)
        np.testing.assert_allclose(ld.place(a, b, poles), ct.place(a, b, poles), rtol=GAIN_RTOL,
                                   atol=1e-12)
    assert unstable > 20  # both kinds were covered


def test_luenberger_and_kalman_designs_equal_python_control():
    for m in MODELS:
        a, _b, c, _d = m.matrices()
        for poles in [(-400.0, -100.0), (-50.0, -60.0), (complex(-80, 30), complex(-80, -30))]:
            for method, fn in (("acker", ct.acker), ("place", ct.place)):
                d = design.design_luenberger_place(poles, m, method=method)
                np.testing.assert_allclose(d.gain, np.asarray(fn(a.T, c.T, poles), float).ravel(),
                                           rtol=GAIN_RTOL)
        for q, r in [(50.0, 1.0), (1.0, 0.01), ([3.0, 700.0], 2.0)]:
            qm = np.diag(q) if isinstance(q, list) else q * np.eye(2)
            k, _s, _e = ct.lqr(a.T, c.T, qm, np.array([[r]]))
            np.testing.assert_allclose(design.design_luenberger_lq(q, r, m).gain, np.ravel(k),
                                       rtol=GAIN_RTOL)
            lg, _p, _e = ct.lqe(a, np.eye(2), c, qm, np.array([[r]]))
            np.testing.assert_allclose(design.design_kalman(q, r, m).gain, np.ravel(lg),
                                       rtol=GAIN_RTOL)


# ------------------------------------------------------------------ LQ
def test_lqr_and_lqe_equal_python_control_on_random_systems():
    rng = np.random.default_rng(18)
    for _ in range(40):
        n = int(rng.integers(2, 5))
        a = rng.normal(0.0, 2.0, (n, n))
        b = rng.normal(0.0, 1.0, (n, 1))
        g = np.eye(n)  # (python-control checks G Q G' symmetric to an absolute eps)
        c = rng.normal(0.0, 1.0, (1, n))
        h = rng.normal(0.0, 1.0, (n, n))
        q = h @ h.T + 0.1 * np.eye(n)
        q = (q + q.T) / 2.0
        r = np.array([[float(rng.uniform(0.01, 10.0))]])
        k_ref, _s, _e = ct.lqr(a, b, q, r)
        np.testing.assert_allclose(ld.lqr(a, b, q, r), k_ref, rtol=GAIN_RTOL, atol=1e-12)
        l_ref, _p, _e = ct.lqe(a, g, c, q, r)
        np.testing.assert_allclose(ld.lqe(a, g, c, q, r), l_ref, rtol=GAIN_RTOL, atol=1e-12)


@pytest.mark.parametrize("observer", OBSERVER_NAMES)
def test_default_lq_designs_equal_python_control(observer):
    """The node's default LQ designs (R per observer, bandwidth per observer, report 6).

    The alpha the light Brent finds equals scipy.optimize.brentq's on the same gap, and the gains
    equal python-control's lqr of (A_a + alpha I, B_a, I3, R).
    """
    m = IDENTIFIED_MODEL
    r, bw = DEFAULT_LQ_R[observer], DEFAULT_LQ_BANDWIDTH[observer]
    d = state_feedback_design._lq_for_bandwidth_search(r, np.eye(3), m, bw)
    aa, ba = m.augmented_matrices()

    def bandwidth_ref(kx, ki):
        acl = aa - ba @ np.array([[kx[0], kx[1], ki]])
        b = np.array([0.0, 0.0, 1.0])
        mag = lambda w: abs(np.linalg.solve(1j * w * np.eye(3) - acl, b)[0])  # noqa: E731
        level = abs(np.linalg.solve(-acl, b)[0]) / math.sqrt(2.0)
        grid = np.logspace(-3, 5, 49)
        i = int(np.flatnonzero(np.array([mag(w) for w in grid]) < level)[0])
        return scipy.optimize.brentq(lambda w: mag(w) - level, grid[i - 1], grid[i], xtol=1e-12,
                                     rtol=1e-12)

    def gap(alpha):
        k = np.ravel(ct.lqr(aa + alpha * np.eye(3), ba, np.eye(3), np.array([[r]]))[0])
        return bandwidth_ref(k[:2], k[2]) - bw

    hi = max(1.0, bw)
    while gap(hi) < 0:
        hi *= 2.0
    alpha_ref = scipy.optimize.brentq(gap, 0.0, hi, xtol=1e-9, rtol=1e-10)
    assert d.alpha == pytest.approx(alpha_ref, abs=2e-9)
    k_ref = np.ravel(ct.lqr(aa + d.alpha * np.eye(3), ba, np.eye(3), np.array([[r]]))[0])
    np.testing.assert_allclose([*d.kx, d.ki], k_ref, rtol=GAIN_RTOL)
    assert design.closed_loop_bandwidth(d.kx, d.ki, m) == pytest.approx(bw, abs=1e-8)
    assert design.closed_loop_bandwidth(d.kx, d.ki, m) == pytest.approx(bandwidth_ref(d.kx, d.ki),
                                                                        rel=1e-11)
    _assert_margins(d.margins, analysis.margins(analysis.state_feedback_open_loop(m, d.kx, d.ki)))


# ------------------------------------------------------------------ margins
def _loops(m: ServoModel):
    """(light polynomials, python-control loop) pairs of every loop the designs check."""
    out = []
    for kp in (3.0, 10.0, 15.0, 80.0):
        out.append((analysis.p_loop_polynomials(m, kp), kp * m.tf()))
    pv = design.design_pv(0.3, 0.2, m)
    for kp, kv in ((pv.kp, pv.kv), (15.5, 0.535), (40.0, 0.1), (5.0, 1.5), (10.0, 0.0)):
        out.append((analysis.pv_loop_polynomials(m, kp, kv), analysis.pv_open_loop(m, kp, kv)))
        for wc, z in ((50.0, 0.9), (200.0, 0.7)):
            pade = 1 if m.delay > 0 else None
            out.append((analysis.pv_loop_polynomials(m, kp, kv, filter_cutoff=wc, filter_damping=z,
                                                     pade_order=pade),
                        analysis.pv_open_loop(m, kp, kv, filter_cutoff=wc, filter_damping=z,
                                              pade_order=pade)))
    for poles in REPORT_POLES:
        d = design.design_state_feedback_place(poles, m)
        out.append((analysis.state_feedback_loop_polynomials(m, d.kx, d.ki),
                    analysis.state_feedback_open_loop(m, d.kx, d.ki)))
    return out


@pytest.mark.parametrize("model", MODELS + _random_models(6, 28))
def test_margins_equal_python_control_stability_margins(model):
    for (num, den), loop in _loops(model):
        _assert_margins(analysis.margins_of(num, den), analysis.margins(loop))


def test_margins_of_random_loops_equal_python_control():
    """Random rational loops (stable and unstable poles, with and without integrators)."""
    rng = np.random.default_rng(38)
    finite_gm = 0
    for _ in range(150):
        zeros = rng.normal(-5.0, 20.0, int(rng.integers(0, 3)))
        poles = (list(rng.normal(-10.0, 15.0, int(rng.integers(1, 4))))
                 + [0.0] * int(rng.integers(0, 3)))
        if not poles:
            poles = [-1.0]
        k = float(rng.uniform(0.1, 500.0))
        num, den = k * np.poly(zeros), np.poly(poles)
        ref = analysis.margins(ct.tf(num, den))
        light = analysis.margins_of(num, den)
        _assert_margins(light, ref)
        finite_gm += math.isfinite(ref.gain_margin)
    assert finite_gm > 30


def test_design_margins_equal_python_control():
    """What the designs (and so the configure response) report."""
    for m in MODELS:
        d = design.design_p(10.0, m)
        _assert_margins(d.margins, analysis.margins(10.0 * m.tf()))
        np.testing.assert_allclose(d.poles, analysis.closed_loop_poles(10.0 * m.tf()), rtol=1e-12)
        d = design.design_pv(0.3, 0.2, m)
        _assert_margins(d.margins, analysis.margins(analysis.pv_open_loop(m, d.kp, d.kv)))
        _assert_margins(d.margins_filtered, analysis.margins(analysis.pv_open_loop(
            m, d.kp, d.kv, filter_cutoff=50.0, filter_damping=0.9,
            pade_order=1 if m.delay > 0 else None)))
        d = design.design_state_feedback_lq(5.0, model=m, bandwidth=13.0)
        _assert_margins(d.margins, analysis.margins(analysis.state_feedback_open_loop(m, d.kx,
                                                                                      d.ki)))


def test_report_margins_from_the_light_path():
    """Report 5.2 / DESIGN 5 numbers straight from the light path (PV: PM 73.2 deg, GM inf)."""
    pv = design.design_pv(0.3, 0.2)
    assert pv.margins.phase_margin == pytest.approx(73.27, abs=0.01)
    assert math.isinf(pv.margins.gain_margin) and math.isnan(pv.margins.w_gain_margin)
    # the plant alone with unit feedback (report 4.5.2: PM 86.166 deg at 1.53 rad/s)
    m = analysis.margins_of(*analysis.p_loop_polynomials(IDENTIFIED_MODEL, 1.0))
    assert m.phase_margin == pytest.approx(86.166, abs=1e-3)
    assert m.w_phase_margin == pytest.approx(1.53, abs=0.01)


# ------------------------------------------------------------------ sampling
def test_c2d_and_discrete_model_equal_python_control():
    rng = np.random.default_rng(48)
    for _ in range(20):
        n = int(rng.integers(1, 4))
        a, b = rng.normal(0.0, 5.0, (n, n)), rng.normal(0.0, 1.0, (n, 1))
        ts = float(rng.uniform(1e-4, 0.05))
        ref = ct.c2d(ct.ss(a, b, np.eye(n), np.zeros((n, 1))), ts, method="zoh")
        phi, gam = zoh(a, b, ts)
        np.testing.assert_allclose(phi, ref.A, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(gam, ref.B, rtol=1e-12, atol=1e-14)
    for m in MODELS:
        for ts in (0.001, 0.002, 0.004, 0.0033):
            for cd in (True, False):
                for pd in (True, False):
                    ref = m.discrete_ss(ts, cd, pd) if (cd or pd) else ct.c2d(m.state_space(), ts,
                                                                              "zoh")
                    for light, r in zip(m.discrete_matrices(ts, cd, pd),
                                        (ref.A, ref.B, ref.C, ref.D)):
                        np.testing.assert_allclose(light, r, rtol=1e-12, atol=1e-14)


def test_c2d_bilinear_equals_scipy_signal_cont2discrete():
    import scipy.signal

    rng = np.random.default_rng(49)
    for _ in range(30):
        n = int(rng.integers(1, 4))
        a, b = rng.normal(0.0, 5.0, (n, n)), rng.normal(0.0, 1.0, (n, 1))
        c, d = rng.normal(0.0, 1.0, (1, n)), rng.normal(0.0, 1.0, (1, 1))
        ts = float(rng.uniform(1e-4, 0.05))
        ref = scipy.signal.cont2discrete((a, b, c, d), ts, method="bilinear")[:4]
        for light, r in zip(ld.c2d_bilinear(a, b, c, d, ts), ref):
            np.testing.assert_allclose(light, r, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="ts"):
        ld.c2d_bilinear(np.eye(1), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), 0.0)


def test_observer_designs_equal_their_python_control_and_scipy_signal_versions():
    """The derivative observer's filter and the Luenberger gains equal scipy's and control's.

    The discrete filter (tustin and zoh) and the Luenberger gains equal what
    scipy.signal.cont2discrete and python-control's acker give (they were built with those).
    """
    import scipy.signal

    from pantograph_control.observers import DerivativeObserver, LuenbergerObserver

    for method in ("tustin", "zoh"):
        obs = DerivativeObserver(ts=0.001, cutoff=50.0, damping=0.9, method=method)
        wc = 50.0
        sys_ = (np.array([[0.0, 1.0], [-wc * wc, -1.8 * wc]]), np.array([[0.0], [wc * wc]]),
                np.array([[0.0, 1.0]]), np.zeros((1, 1)))
        ref = scipy.signal.cont2discrete(sys_, 0.001,
                                         method="bilinear" if method == "tustin" else "zoh")[:4]
        for light, r in zip((obs._ad1, obs._bd1, obs._cd1, obs._dd1), ref):
            np.testing.assert_allclose(light, r, rtol=1e-12, atol=1e-14)
    obs = LuenbergerObserver(ts=0.001, poles=(-400.0, -100.0))
    z = np.exp(np.array([-400.0, -100.0]) * 0.001)
    for joint, dm in enumerate(obs.discrete):
        c = np.array([[1.0, 0.0]])
        ref = np.asarray(ct.acker(dm.phi.T, (c @ dm.phi).T, z), dtype=float).reshape(2)
        np.testing.assert_allclose(obs.gain_discrete[:, joint], ref, rtol=1e-9)


def test_discrete_closed_loop_poles_equal_python_control_closed_loop():
    m = IDENTIFIED_MODEL
    d = design.design_state_feedback_place((-17.0, -40.0, -60.0), m)
    ts = 0.001
    dss = m.discrete_ss(ts)
    n = dss.A.shape[0]
    kfull = np.zeros((1, n))
    kfull[0, :2] = d.kx
    acl = np.block([[dss.A - dss.B @ kfull, -dss.B * d.ki], [np.hstack([-ts * dss.C, [[1.0]]])]])
    np.testing.assert_allclose(np.sort_complex(analysis.discrete_closed_loop_poles(m, ts, d.kx,
                                                                                   d.ki)),
                               np.sort_complex(np.linalg.eigvals(acl)), rtol=1e-12)


# ------------------------------------------------------------------ root search
def test_brentq_port_equals_scipy():
    cases = [(lambda x: x ** 3 - 2.0 * x - 5.0, 2.0, 3.0), (math.cos, 0.0, 3.0),
             (lambda x: math.exp(x) - 50.0, 0.0, 10.0),
             (lambda x: (x - 1e-3) * (x + 7.0), 0.0, 1.0),
             (lambda x: math.atan(x - 0.3), -100.0, 200.0)]
    for f, a, b in cases:
        for xtol, rtol in ((2e-12, 4 * np.finfo(float).eps), (1e-9, 1e-10), (1e-4, 1e-4)):
            assert ld.brentq(f, a, b, xtol, rtol) == scipy.optimize.brentq(f, a, b, xtol=xtol,
                                                                           rtol=rtol)
    with pytest.raises(ValueError, match="different signs"):
        ld.brentq(lambda x: x * x + 1.0, -1.0, 1.0)


# ------------------------------------------------------------------ bad input (same clear errors)
def test_uncontrollable_and_repeated_poles_give_python_controls_errors():
    a = np.array([[-1.0, 0.0], [0.0, -2.0]])
    b = np.array([[1.0], [0.0]])  # second state unreachable
    with pytest.raises(ValueError) as ref:
        ct.acker(a, b, (-3.0, -4.0))
    with pytest.raises(ValueError) as light:
        ld.acker(a, b, (-3.0, -4.0))
    assert str(light.value) == str(ref.value)
    aa, ba = IDENTIFIED_MODEL.augmented_matrices()
    with pytest.raises(ValueError) as ref:
        ct.place(aa, ba, (-10.0, -10.0, -20.0))
    with pytest.raises(ValueError) as light:
        ld.place(aa, ba, (-10.0, -10.0, -20.0))
    assert str(light.value) == str(ref.value)
    with pytest.raises(DesignError,
                       match="state feedback pole placement failed: at least one of the requested "
                             "pole is repeated"):
        design.design_state_feedback_place((-10.0, -10.0, -20.0), method="place")
    # acker takes repeated poles (as python-control's)
    d = design.design_state_feedback_place((-10.0, -10.0, -20.0), method="acker")
    np.testing.assert_allclose([*d.kx, d.ki], np.ravel(ct.acker(aa, ba, (-10.0, -10.0, -20.0))),
                               rtol=GAIN_RTOL)


@pytest.mark.parametrize("poles, msg", [
    ((math.nan, -1.0, -2.0), "poles must be finite"),
    ((1.0, -1.0, -2.0), "negative real part"),
    ((-1.0, -2.0), "expected 3 poles"),
])
def test_bad_poles_still_refused_before_any_numerics(poles, msg):
    with pytest.raises(DesignError, match=msg):
        design.design_state_feedback_place(poles)


def test_unstable_gains_and_bad_lq_weights_still_refused():
    with pytest.raises(DesignError, match="closed loop is unstable"):
        design.state_feedback_from_gains([-5.0, 0.1], -10.0)
    with pytest.raises(DesignError, match="closed loop is unstable"):
        design.pv_from_gains(10.0, -2.0)
    with pytest.raises(DesignError, match="kx must be finite"):
        design.state_feedback_from_gains([math.nan, 0.1], -10.0)
    with pytest.raises(DesignError, match="LQ weight R must be > 0"):
        design.design_state_feedback_lq(0.0)
    with pytest.raises(DesignError, match="positive semi-definite"):
        design.design_state_feedback_lq(1.0, q=[1.0, -1.0, 1.0])


# ----------------------------------------------------------- no heavy imports on the run-time path
def test_controller_run_time_design_path_does_not_load_python_control(fresh_python):
    """The run-time design path loads no python-control, matplotlib or scipy.signal/optimize.

    Every linear controller x observer built and summarised as the controller node does (start-up
    and configure), and the node module imported: no python-control, matplotlib,
    scipy.signal or scipy.optimize in sys.modules.
    """
    code = (
        "import sys, json\n"
        "import pantograph_control.controller_node\n"
        "from pantograph_control.configuration import LoopSettings, build_linear_controller, "
        "summarize\n"
        "from pantograph_control.controllers import CONTROLLER_NAMES, OBSERVER_NAMES\n"
        "for c in CONTROLLER_NAMES:\n"
        "    for o in OBSERVER_NAMES:\n"
        "        s = LoopSettings(controller=c, observer=o)\n"
        "        summarize(build_linear_controller(s), s)\n"
        "s = LoopSettings(controller='state_feedback_place', controller_params={'poles': [-20.0, "
        "-30.0, -40.0], 'method': 'place'})\n"
        "summarize(build_linear_controller(s), s)\n"
        "s = LoopSettings(controller='state_feedback_lq', controller_params={'r': 2.0, 'alpha': "
        "5.0})\n"
        "summarize(build_linear_controller(s), s)\n"
        "from pantograph_control.observers import DerivativeObserver, LuenbergerObserver\n"
        "DerivativeObserver(ts=0.001, method='tustin'); DerivativeObserver(ts=0.001, "
        "method='zoh')\n"
        "LuenbergerObserver(ts=0.001, poles=(-400.0, -100.0))\n"
        "heavy = ['control', 'matplotlib', 'scipy.signal', 'scipy.optimize']\n"
        "print(json.dumps([m for m in heavy if m in sys.modules]))\n"
    )
    assert fresh_python(code) == []


def test_make_controller_gains_equal_python_control_designs():
    """The gains the node runs with, per observer default, equal python-control's acker / lqr."""
    from pantograph_control.configuration import LoopSettings, build_linear_controller

    m = IDENTIFIED_MODEL
    aa, ba = m.augmented_matrices()
    for obs in OBSERVER_NAMES:
        c = build_linear_controller(LoopSettings(controller="state_feedback_place", observer=obs))
        k = np.ravel(ct.acker(aa, ba, DEFAULT_STATE_FEEDBACK_POLES[obs]))
        np.testing.assert_allclose([*c.kx[0], c.ki[0]], k, rtol=GAIN_RTOL)
        c = build_linear_controller(LoopSettings(controller="state_feedback_lq", observer=obs,
                                                 controller_params={"bandwidth": 0.0}))
        k = np.ravel(ct.lqr(aa, ba, np.eye(3), np.array([[DEFAULT_LQ_R[obs]]]))[0])
        np.testing.assert_allclose([*c.kx[0], c.ki[0]], k, rtol=GAIN_RTOL)
