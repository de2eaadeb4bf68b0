"""Discrete observers for both joints (report 6.1-6.3): convergence, delay, interface."""
import control as ct
import numpy as np
import pytest

from pantograph_control.controllers import make_observer
from pantograph_control.joint_designs import DesignError, design_kalman
from pantograph_control.model import ServoModel
from pantograph_control.observers import (DerivativeObserver, KalmanObserver, LuenbergerObserver,
                                          Observer)

TS = 0.001


def simulate(u_fn, n, model=ServoModel(), x0=((0.0, 0.0), (0.0, 0.0)), sub=1):
    """Return the true states of K e^{-ds}/(s(tau s+1)) under the voltages u_fn(k) (2,) of tick k.

    ZOH by python-control's c2d at ts/sub with the delay as a whole number of those steps:
    independent of the observers' delayed discretisation (which test_model checks against an
    ODE solution).  Returns (y, omega, u), y[k] at tick k.
    """
    h = TS / sub
    dsys = ct.c2d(model.state_space(), h, "zoh")
    a, b = np.asarray(dsys.A), np.asarray(dsys.B)[:, 0]
    nd = round(model.delay / h)
    # x0 = (positions (2,), velocities (2,)): rows theta, omega; columns joints
    x = np.array(x0, float)
    us = np.array([u_fn(k) for k in range(n)])
    fine_u = np.repeat(us, sub, axis=0)
    y = np.zeros((n, 2))
    w = np.zeros((n, 2))
    for k in range(n):
        y[k], w[k] = x[0], x[1]
        for i in range(sub):
            j = k * sub + i - nd
            uu = fine_u[j] if j >= 0 else np.zeros(2)
            x = a @ x + np.outer(b, uu)
    return y, w, us


def u_test(k):
    t = k * TS
    return np.array([1.5 * np.sin(2 * np.pi * 1.2 * t) + 0.5,
                     np.sign(np.sin(2 * np.pi * 2.0 * t))])


def run(obs, y, u, reset_pos=(0.0, 0.0), reset_vel=(0.0, 0.0)):
    obs.reset(reset_pos, reset_vel)
    pos = np.zeros_like(y)
    vel = np.zeros_like(y)
    for k in range(y.shape[0]):
        out = obs.update(y[k], u[k])
        pos[k], vel[k] = out.position, out.velocity
    return pos, vel


def test_protocol():
    for o in (DerivativeObserver(TS), LuenbergerObserver(TS), KalmanObserver(TS)):
        assert isinstance(o, Observer)
        assert o.name in ("derivative", "luenberger", "kalman")


@pytest.mark.parametrize("factory, t_conv, tol", [
    (lambda: LuenbergerObserver(TS), 0.15, 1e-3),
    (lambda: KalmanObserver(TS), 0.8, 2e-3),
    (lambda: KalmanObserver(TS, steady_state=True), 0.8, 2e-3),
])
def test_model_based_observers_converge_from_a_wrong_start(factory, t_conv, tol):
    n = 1200
    y, w, u = simulate(u_test, n, x0=((0.1, -0.2), (0.5, -1.0)))
    pos, vel = run(factory(), y, u, reset_pos=(0.0, 0.0), reset_vel=(0.0, 0.0))
    k0 = int(t_conv / TS)
    assert np.abs(vel[:50] - w[:50]).max() > 0.3  # started wrong
    assert np.abs(vel[k0:] - w[k0:]).max() < tol * 100  # rad/s
    assert np.abs(pos[k0:] - y[k0:]).max() < tol


def test_luenberger_is_exact_on_matching_data():
    y, w, u = simulate(u_test, 600)
    pos, vel = run(LuenbergerObserver(TS), y, u)
    assert np.abs(vel - w).max() < 1e-6


def test_delay_compensation_matters():
    y, w, u = simulate(u_test, 800)
    _, v_on = run(LuenbergerObserver(TS, delay_compensation=True), y, u)
    _, v_off = run(LuenbergerObserver(TS, delay_compensation=False), y, u)
    e_on = np.abs(v_on - w)[:, 1].max()
    e_off = np.abs(v_off - w)[:, 1].max()
    assert e_off > 50 * max(e_on, 1e-9)


def test_derivative_observer_tracks_constant_speed():
    n = 600
    y, w, u = simulate(lambda k: np.array([1.0, -2.0]), n)
    obs = DerivativeObserver(TS, cutoff=50.0, damping=0.9)
    pos, vel = run(obs, y, u)
    np.testing.assert_allclose(vel[-1], w[-1], rtol=0.01)
    np.testing.assert_allclose(pos, y)  # position is the measurement
    zoh = DerivativeObserver(TS, method="zoh")
    _, vz = run(zoh, y, u)
    np.testing.assert_allclose(vz[-1], w[-1], rtol=0.02)


def test_derivative_cutoff_trades_noise_for_lag():
    rng = np.random.default_rng(0)
    n = 1000
    y, w, u = simulate(lambda k: np.array([1.0, 1.0]), n)
    noisy = y + rng.normal(0, 2e-4, y.shape)
    _, v_slow = run(DerivativeObserver(TS, cutoff=20.0), noisy, u)
    _, v_fast = run(DerivativeObserver(TS, cutoff=200.0), noisy, u)
    tail = slice(600, None)
    assert np.std(v_slow[tail] - w[tail]) < 0.5 * np.std(v_fast[tail] - w[tail])


def test_derivative_reset_is_bumpless():
    obs = DerivativeObserver(TS)
    obs.reset((0.3, -0.2), (0.0, 0.0))
    out = obs.update((0.3, -0.2), (0.0, 0.0))
    np.testing.assert_allclose(out.velocity, 0.0, atol=1e-12)
    obs.reset((0.3, -0.2), (1.0, -1.0))
    out = obs.update((0.3 + TS, -0.2 - TS), (0.0, 0.0))
    assert out.velocity[0] > 0.5 and out.velocity[1] < -0.5


def test_discrete_luenberger_poles_are_the_mapped_ones():
    obs = LuenbergerObserver(TS, poles=(-400, -100))
    for dm, j in zip(obs.discrete, (0, 1)):
        mcol = obs.gain_discrete[:, j].reshape(2, 1)
        c = np.array([[1.0, 0.0]])
        z = np.sort(np.linalg.eigvals(dm.phi - mcol @ c @ dm.phi).real)
        np.testing.assert_allclose(z, np.sort(np.exp(np.array([-400.0, -100.0]) * TS)), rtol=1e-9)


def test_kalman_discrete_gain_matches_continuous_design():
    obs = KalmanObserver(TS, q=50.0, r=0.1)
    cont = design_kalman(50.0, 0.1).gain
    np.testing.assert_allclose(obs.gain_discrete[:, 0], cont * TS, rtol=0.03)
    # the same at another rate: the mapping keeps the filter's bandwidth
    obs2 = KalmanObserver(0.002, q=50.0, r=0.1)
    np.testing.assert_allclose(obs2.gain_discrete[:, 0], cont * 0.002, rtol=0.05)
    # discrete reading of Q, R gives a very different (measurement-trusting) filter
    obs3 = KalmanObserver(TS, q=50.0, r=0.1, noise="discrete")
    assert obs3.gain_discrete[0, 0] > 0.9


def test_kalman_filterpy_and_steady_state_agree():
    y, w, u = simulate(u_test, 500, x0=((0.05, 0.0), (0.0, 0.0)))
    _, v1 = run(KalmanObserver(TS), y, u)
    _, v2 = run(KalmanObserver(TS, steady_state=True), y, u)
    np.testing.assert_allclose(v1, v2, atol=1e-6)


def test_joints_are_independent_and_per_joint_models():
    ma, mb = ServoModel(gain=1.534, time_constant=0.0439), ServoModel(gain=1.535,
                                                                      time_constant=0.0437)
    obs = LuenbergerObserver(TS, model=(ma, mb))
    assert not np.allclose(obs.discrete[0].phi, obs.discrete[1].phi)
    obs.reset((0.0, 0.0))
    for _ in range(100):
        out = obs.update((0.0, 0.0), (1.0, 0.0))
    assert out.velocity[1] == 0.0 and out.velocity[0] != 0.0


def test_dead_zone_rule_removes_the_estimate_bias():
    """A stuck joint under 0.1 V: the linear model would drift, the stiction rule does not."""
    def final(dz):
        obs = KalmanObserver(TS, dead_zone=dz)
        obs.reset((0.2, 0.2))
        for _ in range(2000):
            out = obs.update((0.2, 0.2), (0.1, -0.1))
        return out.position.copy(), out.velocity.copy()
    p_lin, v_lin = final(0.0)
    p_dz, v_dz = final(0.25)
    assert abs(p_lin[0] - 0.2) > 5e-3 and abs(v_lin[0]) > 0.1  # 0.068 rad/V, 1.53 rad/s/V
    assert abs(p_dz[0] - 0.2) < 1e-9 and abs(v_dz[1]) < 1e-9
    with pytest.raises(DesignError):
        KalmanObserver(TS, dead_zone=-1.0)


def test_bad_input_raises_and_changes_nothing():
    for obs in (DerivativeObserver(TS), LuenbergerObserver(TS), KalmanObserver(TS)):
        obs.reset((0.1, 0.2), (0.3, 0.4))
        out = obs.update((0.1, 0.2), (0.5, 0.5))
        before = out.copy()
        for bad in ([0.1], [0.1, 0.2, 0.3], [np.nan, 0.0], "ab"):
            with pytest.raises(ValueError):
                obs.update(bad, (0.0, 0.0))
        with pytest.raises(ValueError):
            obs.update((0.1, 0.2), (np.inf, 0.0))
        with pytest.raises(ValueError):
            obs.reset((0.0, 0.0, 0.0))
        np.testing.assert_array_equal(obs.output.position, before.position)
        np.testing.assert_array_equal(obs.output.velocity, before.velocity)
        nxt = obs.update((0.1, 0.2), (0.5, 0.5))
        assert np.all(np.isfinite(nxt.velocity))


def test_output_buffers_are_reused():
    obs = LuenbergerObserver(TS)
    obs.reset((0.0, 0.0))
    a = obs.update((0.0, 0.0), (1.0, 1.0))
    kept = a.copy()
    b = obs.update((0.0, 0.0), (1.0, 1.0))
    assert a is b
    assert kept.position is not a.position


def test_factory():
    assert isinstance(make_observer("derivative", {"cutoff": 30.0}, rate=500.0),
                      DerivativeObserver)
    lu = make_observer("luenberger", {}, rate=1000.0)
    assert isinstance(lu, LuenbergerObserver) and lu.dead_zone == 0.25
    lq = make_observer("luenberger", {"method": "lq", "q": 50.0, "r": 1.0})
    assert np.all(np.real(lq.continuous_poles) < 0)
    kf = make_observer("kalman", {"q": 50.0, "r": 0.1, "steady_state": True}, rate=1000.0)
    assert isinstance(kf, KalmanObserver) and kf.steady_state
    with pytest.raises(DesignError, match="unknown observer"):
        make_observer("magic")
    with pytest.raises(DesignError, match="unknown .*parameter"):
        make_observer("kalman", {"qq": 1.0})
    with pytest.raises(DesignError, match="poles"):
        make_observer("luenberger", {"poles": (-400.0, 5.0)})
    with pytest.raises(DesignError):
        make_observer("derivative", {"cutoff": -1.0})
    with pytest.raises(DesignError, match="rate"):
        make_observer("derivative", {}, rate=0.0)
    with pytest.raises(DesignError, match="Nyquist"):
        make_observer("derivative", {"cutoff": 5000.0}, rate=1000.0)


@pytest.mark.parametrize("name", ["kalman", "luenberger"])
def test_friction_in_the_prediction_follows_a_slowly_moving_joint(name):
    """The friction in the prediction follows a slowly moving joint.

    pantograph_sim plant (dead zone 0.25 V, Stribeck friction to 0 at 0.1 rad/s), a P loop on the
    encoder dragging the joint along a 0.06 rad/s ramp (it stick-slips inside the Stribeck band, as
    the 2 cm circle's joints do). With the friction taken off the applied voltage (the default)
    the estimate stays closer than with the dead-zone rule alone (friction_stribeck_velocity 0,
    stiction_velocity 0.2: the former default), which calls the crawling joint stuck.
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    def estimate_errors(params):
        """RMS position [rad] and velocity [rad/s] errors of joint A after 0.5 s."""
        plant = PantographPlant(PlantConfig(), TS)
        plant.reset((0.0, 0.0))
        obs = make_observer(name, params, ServoModel(), 1000.0)
        obs.reset((0.0, 0.0))
        pos, vel = [], []
        for k in range(4000):
            t = k * TS
            y = plant.measure()
            r = 0.06 * t
            u = np.array([0.06 / 1.53 + 30.0 * (r - y[0]), -(0.06 / 1.53 + 30.0 * (r + y[1]))])
            out = obs.update(y, u)
            if t >= 0.5:
                pos.append(plant.position[0] - out.position[0])
                vel.append(plant.velocity[0] - out.velocity[0])
            plant.step(u)
        return float(np.sqrt(np.mean(np.square(pos)))), float(np.sqrt(np.mean(np.square(vel))))

    (p_with, v_with) = estimate_errors({})
    (p_without, v_without) = estimate_errors({"friction_stribeck_velocity": 0.0,
                                              "stiction_velocity": 0.2})
    # measured: Kalman 0.9 vs 2.1 mrad, 0.028 vs 0.061 rad/s; Luenberger 0.42 vs 0.42 mrad, 0.015
    # vs 0.027 rad/s
    assert v_with < 0.65 * v_without, (v_with, v_without)
    assert p_with < 1.1 * p_without, (p_with, p_without)
    if name == "kalman":
        assert p_with < 0.6 * p_without, (p_with, p_without)


def test_kalman_band_gain_corrects_with_the_band_gain_only_below_band_velocity():
    """One update from the same state with band_gain on and off.

    The prediction is the same, the correction differs by (M_band - M) innovation on a joint whose
    estimated speed is below band_velocity (joint A: 0.05 rad/s) and not at all on the other (joint
    B: 0.5 rad/s).
    """
    on = make_observer("kalman", {"band_gain": True}, ServoModel(), 1000.0)
    off = make_observer("kalman", {"band_gain": False}, ServoModel(), 1000.0)
    assert on.band_gain and not off.band_gain
    assert on.band_velocity == pytest.approx(0.15)
    # the band's gain is far larger: the model's error grows there (pole (K slope - 1) / tau > 0)
    assert on.gain_band[1, 0] > 20.0 * on.gain_discrete[1, 0]
    for obs in (on, off):
        obs.reset((0.1, -0.1), (0.05, 0.5), (1.0, 1.0))
    a = on.update((0.101, -0.099), (1.0, 1.0)).copy()
    b = off.update((0.101, -0.099), (1.0, 1.0)).copy()
    np.testing.assert_allclose(a.innovation, b.innovation, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.position[0] - b.position[0],
                               (on.gain_band[0, 0] - on.gain_discrete[0, 0]) * a.innovation[0],
                               rtol=1e-9)
    np.testing.assert_allclose(a.velocity[0] - b.velocity[0],
                               (on.gain_band[1, 0] - on.gain_discrete[1, 0]) * a.innovation[0],
                               rtol=1e-9)
    assert a.position[1] == b.position[1] and a.velocity[1] == b.velocity[1]


def test_kalman_band_gain_follows_a_joint_that_sticks():
    """A joint stuck at 0 (encoder constant) under 0.1 V, the estimate starting at 0.08 rad/s.

    The friction model sees the joint moving (hardly any friction at that speed), and with the
    report's single gain the estimate keeps moving for 50 ms (0.05 rad/s left); with the band gain
    it stops.
    """
    speeds = {}
    for band in (True, False):
        obs = make_observer("kalman", {"band_gain": band}, ServoModel(), 1000.0)
        obs.reset((0.0, 0.0), (0.08, 0.08), (0.1, 0.1))
        for _ in range(50):
            out = obs.update((0.0, 0.0), (0.1, 0.1))
        speeds[band] = abs(float(out.velocity[0]))
    assert speeds[False] > 0.04, speeds
    assert speeds[True] < 0.005, speeds


@pytest.mark.parametrize("params,text", [
    ({"band_gain": True, "steady_state": False}, "steady_state"),
    ({"band_gain": True, "dead_zone": 0.0}, "friction model"),
    ({"band_gain": True, "friction_stribeck_velocity": 0.0}, "friction model"),
    ({"band_gain": True, "band_velocity": 0.0}, "band_velocity"),
    ({"band_gain": True, "band_velocity": float("nan")}, "band_velocity"),
    ({"band_gain": "yes"}, "band_gain"),
])
def test_kalman_band_gain_refuses_what_it_cannot_do(params, text):
    with pytest.raises(DesignError, match=text):
        make_observer("kalman", params, ServoModel(), 1000.0)


def test_kalman_band_gain_defaults_on_only_where_it_applies():
    assert make_observer("kalman", {}, ServoModel(), 1000.0).band_gain
    assert not make_observer("kalman", {"steady_state": False}, ServoModel(), 1000.0).band_gain
    assert not make_observer("kalman", {"dead_zone": 0.0}, ServoModel(), 1000.0).band_gain
    assert not KalmanObserver(TS).band_gain  # the class itself: the report's filter
