"""Plant dynamics: exact ZOH, delay, saturation, asymmetry, coupling, configuration tau."""

import math

import control
import numpy as np
import pytest

from pantograph_common import report as report_data
from pantograph_sim import MotorParameters, PantographPlant, PlantConfig, simulate_open_loop

K, TAU = 1.53, 0.0439


def step_response(t, k=K, tau=TAU):
    """Unit-step response of K/(s(tau s + 1)) (0 for t <= 0)."""
    t = np.maximum(np.asarray(t, dtype=float), 0.0)
    return k * (t - tau * (-np.expm1(-t / tau)))


def response(t, u, dt, delay=0.0, k=K, tau=TAU):
    """Exact response to a zero-order-held sequence u (N,) by superposition of delayed steps."""
    du = np.diff(np.concatenate(([0.0], u)))
    return sum(d * step_response(t - j * dt - delay, k, tau) for j, d in enumerate(du) if d != 0)


def ideal(**kw):
    return PlantConfig.ideal(**kw)


def test_zoh_trajectory_equals_python_control_c2d():
    dt = 0.002
    rng = np.random.default_rng(1)
    u = rng.uniform(-8, 8, size=(400, 2))
    plant = PantographPlant(ideal(), dt)
    pos, _ = simulate_open_loop(plant, u)
    sysd = control.c2d(control.ss([[0, 1], [0, -1 / TAU]], [[0], [K / TAU]], np.eye(2),
                                  np.zeros((2, 1))), dt, "zoh")
    x = np.zeros(2)
    for k in range(len(u)):
        x = sysd.A @ x + sysd.B[:, 0] * u[k, 0]
    assert pos[-1, 0] == pytest.approx(x[0], rel=1e-10, abs=1e-12)
    assert plant.velocity[0] == pytest.approx(x[1], rel=1e-10, abs=1e-12)
    resp = control.forced_response(sysd, U=u[:, 1])  # the same for motor B
    np.testing.assert_allclose(pos[:-1, 1], resp.outputs[0], rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("dt", [1e-3, 0.0007, 0.05])
def test_step_response_is_the_analytic_one_at_any_rate(dt):
    n = int(round(0.5 / dt))
    plant = PantographPlant(ideal(), dt)
    pos, meas = simulate_open_loop(plant, np.tile([1.0, -2.0], (n, 1)))
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(pos[:, 0], step_response(t), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(pos[:, 1], -2 * step_response(t), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(meas, pos)  # ideal: no quantisation, no noise
    assert plant.time == pytest.approx(n * dt)


def test_integer_delay_shifts_the_response_by_exactly_d():
    dt, d = 1e-3, 0.01
    rng = np.random.default_rng(2)
    u = rng.uniform(-3, 3, size=(300, 2))
    p0 = PantographPlant(ideal(), dt)
    p1 = PantographPlant(ideal(motor=MotorParameters(delay=d)).with_motors(delay=d), dt)
    pos0, _ = simulate_open_loop(p0, u)
    pos1, _ = simulate_open_loop(p1, u)
    shift = 10
    assert np.all(pos1[:shift + 1] == 0.0)
    np.testing.assert_allclose(pos1[shift:], pos0[:-shift], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("dt,d", [(1e-3, 0.0137), (0.05, 0.01), (0.002, 0.0031)])
def test_fractional_delay_is_exact(dt, d):
    rng = np.random.default_rng(3)
    u = rng.uniform(-2, 2, size=(120, 2))
    plant = PantographPlant(ideal().with_motors(delay=d), dt)
    pos, _ = simulate_open_loop(plant, u)
    t = np.arange(len(u) + 1) * dt
    np.testing.assert_allclose(pos[:, 0], response(t, u[:, 0], dt, d), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pos[:, 1], response(t, u[:, 1], dt, d), rtol=1e-9, atol=1e-12)


def test_measured_delay_of_the_default_plant_equals_d():
    dt = 1e-3
    plant = PantographPlant(PlantConfig(), dt)
    pos, _ = simulate_open_loop(plant, np.ones((40, 2)))
    first = int(np.argmax(pos[:, 0] != 0.0))
    # Position is exactly 0 up to t = d and moves in the next sample.
    assert (first - 1) * dt == pytest.approx(0.01)
    # applied_voltage shows the delayed command: 0 until d has passed.
    plant.reset()
    seen = []
    for _ in range(15):
        plant.step((1.0, 1.0))
        seen.append(plant.applied_voltage[0])
    assert seen[:10] == [0.0] * 10 and seen[10:] == [1.0] * 5


def test_default_1v_step_matches_g_within_one_encoder_count():
    # Issue 4 "done when": defaults (dead zone, Stribeck branch, quantisation, delay, tau(q)).
    dt = 1e-3
    plant = PantographPlant(PlantConfig(), dt)
    _, meas = simulate_open_loop(plant, np.ones((500, 2)))
    t = np.arange(501) * dt
    err = np.abs(meas - step_response(t - 0.01)[:, None])
    assert err.max() <= 2 * np.pi / 4096


def test_saturation_holds_at_the_voltage_limit():
    cfg = ideal(motor_b=MotorParameters(voltage_limit=5.0, delay=0.0, dead_zone=0.0))
    plant = PantographPlant(cfg, 1e-3)
    pos, _ = simulate_open_loop(plant, np.tile([25.0, -25.0], (400, 1)))
    np.testing.assert_array_equal(plant.applied_voltage, [10.0, -5.0])
    np.testing.assert_allclose(plant.velocity, [K * 10, -K * 5], rtol=1e-3)
    t = np.arange(401) * 1e-3
    np.testing.assert_allclose(pos[:, 0], 10 * step_response(t), rtol=1e-11, atol=1e-13)


def test_asymmetry_makes_a_symmetric_sine_drift():
    dt, amp, w = 1e-3, 1.0, 2 * np.pi * 0.75
    period = 2 * np.pi / w
    n = int(round(8 * period / dt))
    t = np.arange(n) * dt
    u = np.column_stack([amp * np.sin(w * (t + dt / 2))] * 2)  # midpoint-sampled sine
    cfg = PlantConfig(motor_a=MotorParameters(delay=0.0, dead_zone=0.0, asymmetry=0.1),
                      motor_b=MotorParameters(delay=0.0, dead_zone=0.0), quantise=False,
                      configuration_dependent_tau=False)
    pos, _ = simulate_open_loop(PantographPlant(cfg, dt), u)
    i3, i8 = int(round(3 * period / dt)), n
    drift_a = pos[i8, 0] - pos[i3, 0]
    drift_b = pos[i8, 1] - pos[i3, 1]
    # Mean speed K a mean|V| = K a 2 A / pi while the drive is symmetric.
    expected = K * 0.1 * 2 * amp / np.pi * (i8 - i3) * dt
    assert drift_a == pytest.approx(expected, rel=0.02)
    assert abs(drift_b) < 1e-3 * expected


def test_coupling_fraction_of_the_other_motor_and_limit():
    cfg = ideal(coupling=0.03)
    plant = PantographPlant(cfg, 1e-3)
    simulate_open_loop(plant, np.tile([1.0, 0.0], (500, 1)))
    wa, wb = plant.velocity
    assert wb / wa == pytest.approx(0.03, rel=1e-3)
    with pytest.raises(ValueError, match="coupling"):
        PlantConfig(coupling=0.06)


def _identify(plant, volts, dt, t_end=0.35):
    """K and tau of one motor from a step from rest (true velocity, like 4.2.2)."""
    n = int(round(t_end / dt))
    vel = []
    for _ in range(n):
        plant.step(volts)
        vel.append(plant.velocity.copy())
    vel = np.array(vel)
    t = (np.arange(n) + 1) * dt
    out = []
    for i in range(2):
        if volts[i] == 0:
            out.append((0.0, 0.0, vel[:, i]))
            continue
        w_ss = vel[-1, i]
        t_move = t[np.argmax(vel[:, i] != 0)] - dt
        t63 = np.interp(0.632, vel[:, i] / w_ss, t)
        out.append((w_ss / volts[i], t63 - t_move, vel[:, i]))
    return out


def test_both_motors_at_once_change_k_and_tau_under_5_percent():
    # Table 4 experiment with the default plant (coupling 0 ... 0.05 allowed, default 0).
    dt = 1e-3
    for coupling in (0.0, 0.02):
        single = _identify(PantographPlant(PlantConfig(coupling=coupling), dt), (0.6, 0.0), dt)
        for va, vb in [(0.6, 0.6), (0.6, 1.2), (1.2, 0.6)]:
            both = _identify(PantographPlant(PlantConfig(coupling=coupling), dt), (va, vb), dt)
            assert both[0][0] == pytest.approx(single[0][0], rel=0.05)
            assert both[0][1] == pytest.approx(single[0][1], rel=0.05)


def test_identified_k_and_tau_match_table_1_and_tau_drops_at_limits():
    dt = 1e-3
    home = _identify(PantographPlant(PlantConfig(), dt), (0.6, 0.0), dt)[0]
    assert home[0] == pytest.approx(K, rel=0.01)
    assert home[1] == pytest.approx(TAU, rel=0.05)
    plant = PantographPlant(PlantConfig(), dt)
    plant.reset(position=(np.radians(45), 0.0))
    limit = _identify(plant, (0.6, 0.0), dt)[0]
    assert limit[0] == pytest.approx(K, rel=0.01)           # K unchanged (Table 3)
    assert 0.78 < limit[1] / home[1] < 0.90                   # tau about -15 %
    off = _identify(PantographPlant(PlantConfig(configuration_dependent_tau=False), dt),
                    (0.6, 0.0), dt)[0]
    assert off[1] == pytest.approx(home[1], rel=0.01)


def test_time_constants_reproduce_table_3():
    cfg = PlantConfig(motor_a=MotorParameters(time_constant=report_data.IDENTIFIED_A[1]),
                      motor_b=MotorParameters(time_constant=report_data.IDENTIFIED_B[1]))
    plant = PantographPlant(cfg, 1e-3)
    for tha, thb, motor, _, _, tau, _ in report_data.TABLE_3_LIMIT_CONFIGURATIONS:
        plant.reset(position=(math.radians(tha), math.radians(thb)))
        model = plant.time_constants[0 if motor == "a" else 1]
        assert model == pytest.approx(tau, rel=0.08)
        assert model < 0.9 * cfg.motor_a.time_constant
    plant.reset()
    np.testing.assert_allclose(plant.time_constants, [0.0439, 0.0437])
