"""Encoder, noise, determinism, disturbances (5.4.2) and input validation of the plant."""

import math

import numpy as np
import pytest

from pantograph_sim import (
    ENCODER_RESOLUTION,
    Disturbance,
    MotorParameters,
    PantographPlant,
    PlantConfig,
    Sinusoid,
    simulate_open_loop,
)

DT = 1e-3
K, TAU = 1.53, 0.0439


def fit_sine(t, y, w):
    """Amplitude and phase of y at frequency w [rad/s] (least squares with offset and drift)."""
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t])
    c, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return math.hypot(c[0], c[1]), math.atan2(c[1], c[0])


def test_encoder_quantisation_is_one_count_of_0_0879_deg():
    assert math.degrees(ENCODER_RESOLUTION) == pytest.approx(0.0879, abs=1e-4)
    plant = PantographPlant(PlantConfig(), DT)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.0, 1.0, size=(200, 2)):
        plant.reset(position=q)
        y = plant.measure()
        counts = y / ENCODER_RESOLUTION
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
        assert np.all(np.abs(y - q) <= ENCODER_RESOLUTION / 2 + 1e-15)
    plant = PantographPlant(PlantConfig(quantise=False), DT)
    plant.reset(position=(0.123456, -0.5))
    np.testing.assert_array_equal(plant.measure(), [0.123456, -0.5])
    coarse = PantographPlant(PlantConfig(encoder_counts=360), DT)
    coarse.reset(position=(math.radians(10.4), 0.0))
    assert math.degrees(coarse.measure()[0]) == pytest.approx(10.0)


def test_zero_encoders_reads_relative_angles():
    plant = PantographPlant(PlantConfig(quantise=False), DT)
    plant.reset(position=(0.3, -0.2))
    plant.zero_encoders()
    np.testing.assert_array_equal(plant.measure(), [0.0, 0.0])
    np.testing.assert_array_equal(plant.position, [0.3, -0.2])


def _noisy_run(seed, n=300):
    plant = PantographPlant(PlantConfig(measurement_noise_std=1e-3, seed=seed), DT)
    _, meas = simulate_open_loop(plant, np.tile([1.0, -1.0], (n, 1)))
    return plant, meas


def test_equal_seeds_give_identical_samples_and_different_seeds_differ():
    _, a = _noisy_run(7)
    _, b = _noisy_run(7)
    _, c = _noisy_run(8)
    np.testing.assert_array_equal(a, b)
    assert np.mean(a != c) > 0.9
    # Reset repeats the samples; measure() is repeatable within a step.
    plant, _ = _noisy_run(7)
    plant.reset()
    _, again = simulate_open_loop(plant, np.tile([1.0, -1.0], (300, 1)))
    np.testing.assert_array_equal(again, a)
    np.testing.assert_array_equal(plant.measure(), plant.measure())


def test_noise_statistics_and_independence_of_measure_calls():
    std = 2e-3
    plant = PantographPlant(PlantConfig(quantise=False, measurement_noise_std=std, seed=3), DT)
    n = 3000
    noise = np.empty((n, 2))
    for k in range(n):
        plant.step((0.0, 0.0))          # at rest (dead zone): only noise changes
        noise[k] = plant.measure() - plant.position
    assert np.std(noise, axis=0) == pytest.approx([std, std], rel=0.08)
    assert abs(np.mean(noise)) < 4 * std / math.sqrt(n)
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.1
    # The sample at step k does not depend on how often measure() was called before.
    other = PantographPlant(PlantConfig(quantise=False, measurement_noise_std=std, seed=3), DT)
    for _ in range(n):
        other.step((0.0, 0.0))
    np.testing.assert_array_equal(other.measure() - other.position, noise[-1])


def test_report_5_4_2_output_disturbance_and_measurement_noise():
    for amp in (0.005, 0.02):
        plant = PantographPlant(PlantConfig(quantise=False), DT)
        plant.set_disturbance(Disturbance.report_5_4_2(amp))
        n = int(4 * math.pi / 0.5 / DT)      # one period of 0.5 rad/s
        t = np.arange(n) * DT
        meas, out = np.empty((n, 2)), np.empty((n, 2))
        for k in range(n):
            meas[k] = plant.measure()
            out[k] = plant.output
            plant.step((0.0, 0.0))           # open loop at rest: the motors stay put
        np.testing.assert_array_equal(plant.position, [0.0, 0.0])
        expect_out = amp * np.sin(0.5 * t)
        np.testing.assert_allclose(out[:, 0], expect_out, atol=1e-15)
        np.testing.assert_allclose(meas[:, 1], expect_out + amp * np.sin(50 * t), atol=1e-15)
        a50, _ = fit_sine(t, meas[:, 0] - out[:, 0], 50.0)
        assert a50 == pytest.approx(amp, rel=1e-9)


def test_output_disturbance_is_quantised_by_the_encoder():
    plant = PantographPlant(PlantConfig(), DT)
    plant.set_disturbance(output_sines=[Sinusoid(0.02, 0.5)])
    n = int(4 * math.pi / DT)
    t = np.arange(n) * DT
    meas = np.empty(n)
    for k in range(n):
        meas[k] = plant.measure()[0]
        plant.step((0.0, 0.0))
    amp, _ = fit_sine(t, meas, 0.5)
    assert amp == pytest.approx(0.02, abs=ENCODER_RESOLUTION / 2)
    counts = meas / ENCODER_RESOLUTION
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)


def test_input_step_disturbance_off_the_grid_is_exact():
    plant = PantographPlant(PlantConfig.ideal(), DT)
    plant.set_disturbance(input_step=(0.5, -1.0), input_step_time=0.0505)
    pos, _ = simulate_open_loop(plant, np.zeros((300, 2)))
    t = np.arange(301) * DT - 0.0505
    s = np.maximum(t, 0)
    expect = K * (s - TAU * -np.expm1(-s / TAU))
    np.testing.assert_allclose(pos[:, 0], 0.5 * expect, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(pos[:, 1], -1.0 * expect, rtol=1e-9, atol=1e-13)
    # The disturbance is a torque at the motor: applied (amplifier) voltage stays 0.
    np.testing.assert_array_equal(plant.applied_voltage, [0.0, 0.0])


def test_input_sine_disturbance_gain_and_phase():
    w, amp = 10.0, 1.0
    plant = PantographPlant(PlantConfig.ideal(), DT)
    plant.set_disturbance(input_sines=(Sinusoid(amplitude=(amp, 2 * amp), frequency=w),),
                          start_time=0.0)
    n = int(3.0 / DT)
    vel = np.empty((n, 2))
    for k in range(n):
        plant.step((0.0, 0.0))
        vel[k] = plant.velocity
    t = (np.arange(n) + 1) * DT
    keep = t > 1.0                          # after the transient (tau = 0.044 s)
    for i, scale in ((0, 1.0), (1, 2.0)):
        a, ph = fit_sine(t[keep], vel[keep, i], w)
        assert a == pytest.approx(scale * amp * K / math.hypot(1, w * TAU), rel=1e-3)
        assert ph == pytest.approx(-math.atan(w * TAU), abs=1e-3)


def test_disturbance_start_time_and_clear():
    plant = PantographPlant(PlantConfig.ideal(), DT)
    plant.set_disturbance(input_step=(1.0, 1.0), start_time=0.1)
    simulate_open_loop(plant, np.zeros((100, 2)))
    np.testing.assert_array_equal(plant.position, [0.0, 0.0])   # not started before 0.1 s
    simulate_open_loop(plant, np.zeros((50, 2)))
    assert plant.position[0] > 0.0
    plant.clear_disturbance()
    assert plant.disturbance.is_empty
    plant.reset()
    simulate_open_loop(plant, np.zeros((50, 2)))
    np.testing.assert_array_equal(plant.position, [0.0, 0.0])


@pytest.mark.parametrize("kwargs", [
    dict(noise_std=-1.0), dict(noise_std=float("nan")), dict(input_step=(1.0, 2.0, 3.0)),
    dict(input_step="ab"), dict(input_step_time=-1.0), dict(output_sines=[1.0]),
    dict(start_time=float("inf")), dict(bogus=1.0),
])
def test_bad_disturbances_are_rejected_without_change(kwargs):
    plant = PantographPlant(PlantConfig(), DT)
    plant.set_disturbance(noise_std=1e-3)
    before = plant.disturbance
    with pytest.raises(ValueError):
        plant.set_disturbance(**kwargs)
    assert plant.disturbance is before
    for bad in (dict(frequency=-1.0), dict(frequency=float("nan")), dict(amplitude=(1, 2, 3)),
                dict(phase=None)):
        with pytest.raises(ValueError):
            Sinusoid(**bad)


def _snapshot(plant):
    return (plant.time, plant.steps, plant.position.tolist(), plant.velocity.tolist(),
            plant.applied_voltage.tolist(), plant.measure().tolist(), plant.stuck)


@pytest.mark.parametrize("bad", [
    (float("nan"), 0.0), [0.0, float("inf")], (1.0, 2.0, 3.0), (1.0,), np.zeros((2, 1)),
    np.zeros(3), "ab", None, 1.0, [True, 1.0], np.array(["1", "2"]), [1.0, "2"],
    np.array([1 + 1j, 0]),
])
def test_bad_voltage_is_rejected_without_state_change(bad):
    cfg = PlantConfig(measurement_noise_std=1e-3)
    plant, twin = PantographPlant(cfg, DT), PantographPlant(cfg, DT)
    for p in (plant, twin):
        simulate_open_loop(p, np.tile([2.0, -1.0], (20, 1)))
    before = _snapshot(plant)
    with pytest.raises(ValueError, match="voltage"):
        plant.step(bad)
    assert _snapshot(plant) == before
    # The command history is untouched too: both continue identically.
    u = np.tile([0.5, 3.0], (30, 1))
    np.testing.assert_array_equal(simulate_open_loop(plant, u)[1], simulate_open_loop(twin, u)[1])


def test_accepted_voltage_forms():
    plant = PantographPlant(PlantConfig.ideal(), DT)
    for v in ((1.0, 2.0), [1, 2], np.array([1.0, 2.0]), np.array([1, 2]),
              np.array([1.0, 2.0], dtype=np.float32), (np.float64(1.0), np.int64(2))):
        plant.step(v)
        np.testing.assert_array_equal(plant.applied_voltage, [1.0, 2.0])


def test_bad_reset_and_config_are_rejected():
    plant = PantographPlant(PlantConfig(), DT)
    simulate_open_loop(plant, np.ones((10, 2)))
    before = _snapshot(plant)
    for kw in (dict(position=(np.nan, 0.0)), dict(velocity=(1.0,)), dict(seed=-1)):
        with pytest.raises(ValueError):
            plant.reset(**kw)
        assert _snapshot(plant) == before
    with pytest.raises(ValueError, match="voltages"):
        simulate_open_loop(plant, np.ones((5, 3)))
    with pytest.raises(ValueError, match="finite"):
        simulate_open_loop(plant, [[1.0, np.nan]])
    assert _snapshot(plant) == before
    for kw in (dict(encoder_counts=0), dict(seed=-1), dict(quantise="yes"),
               dict(measurement_noise_std=-1.0), dict(motor_a="fast"), dict(coupling=np.nan),
               dict(tau_reduction_at_limit=1.0), dict(limit_angle=0.0)):
        with pytest.raises(ValueError):
            PlantConfig(**kw)
    for dt in (0.0, -1e-3, float("nan"), "1e-3"):
        with pytest.raises(ValueError, match="dt"):
            PantographPlant(PlantConfig(), dt)
    with pytest.raises(ValueError, match="config"):
        PantographPlant(MotorParameters(), DT)


def test_reset_state_and_noise_seed_override():
    plant = PantographPlant(PlantConfig(quantise=False), DT)
    plant.reset(position=(0.1, -0.1), velocity=(2.0, 0.0))
    assert plant.time == 0.0 and plant.stuck == (False, True)
    np.testing.assert_array_equal(plant.velocity, [2.0, 0.0])
    plant.step((0.0, 0.0))
    assert plant.position[0] > 0.1 and plant.position[1] == -0.1
    cfg = PlantConfig(measurement_noise_std=1e-3, seed=1)
    p1, p2 = PantographPlant(cfg, DT), PantographPlant(replace_seed(cfg, 5), DT)
    p1.reset(seed=5)
    np.testing.assert_array_equal(p1.measure(), p2.measure())


def replace_seed(cfg, seed):
    from dataclasses import replace
    return replace(cfg, seed=seed)
