"""Dead zone / static friction (report 4.2.5, 5.1, 5.4.1): no start below 0.25 V, real sticking."""



import numpy as np
import pytest

from pantograph_sim import (
    ENCODER_RESOLUTION,
    MotorParameters,
    PantographPlant,
    PlantConfig,
    simulate_open_loop,
)

DT = 1e-3


def test_slow_ramp_from_rest_does_not_move_below_the_dead_zone():
    # Experiment 4 (4.2.5): ramp 0 -> 0.5 V over 2 s on A, 0 -> -0.5 V on B.
    plant = PantographPlant(PlantConfig(), DT)
    n = 2000
    ramp = np.linspace(0.0, 0.5, n)
    applied, moved = [], []
    for v in ramp:
        plant.step((v, -v))
        applied.append(plant.applied_voltage.copy())
        moved.append(plant.position.copy())
    applied, moved = np.array(applied), np.array(moved)
    below = np.abs(applied) <= 0.25
    assert np.all(moved[below] == 0.0)
    assert np.all(plant.measure() != 0.0)
    first = int(np.argmax(moved[:, 0] != 0.0))
    # It starts in the first step whose voltage exceeds 0.25 V.
    assert applied[first - 1, 0] <= 0.25 < applied[first, 0]
    assert moved[-1, 0] > 0.01 and moved[-1, 1] < -0.01


@pytest.mark.parametrize("volts,moves", [(0.2, False), (-0.2, False), (0.25, False),
                                         (0.3, True), (-0.3, True)])
def test_step_from_rest_starts_only_above_0_25_v(volts, moves):
    plant = PantographPlant(PlantConfig(), DT)
    pos, meas = simulate_open_loop(plant, np.tile([volts, 0.0], (1000, 1)))
    if moves:
        assert abs(pos[-1, 0]) > 50 * ENCODER_RESOLUTION
        assert np.sign(pos[-1, 0]) == np.sign(volts)
        assert plant.stuck == (False, True)
    else:
        assert np.all(pos == 0.0) and np.all(meas == 0.0)
        assert plant.stuck == (True, True)


def test_without_dead_zone_small_voltages_move():
    plant = PantographPlant(PlantConfig().with_motors(dead_zone=0.0), DT)
    pos, _ = simulate_open_loop(plant, np.tile([0.1, -0.05], (500, 1)))
    assert pos[-1, 0] > 0 and pos[-1, 1] < 0


@pytest.mark.parametrize("v_oppose", [0.0, 0.1, 0.2, 0.25])
def test_coasting_motor_stops_exactly_and_stays_stuck(v_oppose):
    plant = PantographPlant(PlantConfig().with_motors(delay=0.0), DT)
    plant.reset(velocity=(1.0, -1.0))
    vel, pos = [], []
    for _ in range(600):
        plant.step((-v_oppose, v_oppose))   # opposing the motion, inside the dead zone
        vel.append(plant.velocity.copy())
        pos.append(plant.position.copy())
    vel, pos = np.array(vel), np.array(pos)
    for i, sgn in ((0, 1.0), (1, -1.0)):
        stop = int(np.argmax(vel[:, i] == 0.0))
        assert stop > 0 and np.all(vel[stop:, i] == 0.0)       # exactly zero, no chattering
        assert np.all(sgn * vel[:stop, i] > 0.0)               # never reverses
        assert np.all(pos[stop:, i] == pos[stop, i])           # held
    assert plant.stuck == (True, True)


def test_moving_motor_keeps_moving_with_a_small_assisting_voltage():
    # Kinetic friction at speed is ~0 (Tables 1-2: the same K from 0.6 to 1.5 V).
    plant = PantographPlant(PlantConfig().with_motors(delay=0.0), DT)
    plant.reset(velocity=(1.0, -1.0))
    simulate_open_loop(plant, np.tile([0.2, -0.2], (600, 1)))
    np.testing.assert_allclose(plant.velocity, [1.53 * 0.2, -1.53 * 0.2], rtol=1e-5)


def test_voltage_above_the_dead_zone_reverses_a_coasting_motor():
    plant = PantographPlant(PlantConfig().with_motors(delay=0.0), DT)
    plant.reset(velocity=(1.0, 0.0))
    for _ in range(600):
        plant.step((-0.4, 0.0))
    assert plant.velocity[0] < -0.1 and plant.stuck == (False, True)


def _p_loop(cfg, kp, ref, seconds=3.0):
    """P control on the encoder with one sample of computation delay (DESIGN section 3)."""
    plant = PantographPlant(cfg, DT)
    u = np.zeros(2)
    pos = []
    for _ in range(int(seconds / DT)):
        y = plant.measure()
        plant.step(u)
        u = kp * (ref - y)
        pos.append(plant.position.copy())
    return plant, np.array(pos), u


@pytest.mark.parametrize("kp", [3.0, 10.0])
def test_p_control_leaves_a_steady_error_like_the_bench(kp):
    # Experiment 8 (5.1): Kp 3 and 10 leave a steady error on the bench (dead zone).
    ref = np.array([0.2, -0.2])
    plant, pos, u = _p_loop(PlantConfig(), kp, ref)
    err = ref - pos[-1]
    assert np.all(np.abs(err) > 2 * ENCODER_RESOLUTION)
    assert np.all(np.abs(u) < 0.25)                          # residual voltage inside dead zone
    assert plant.stuck == (True, True)
    assert np.all(pos[-1000:] == pos[-1])                    # stuck for the last second
    # The error comes from friction: without it the same loop converges to the encoder count.
    _, pos0, _ = _p_loop(PlantConfig().with_motors(dead_zone=0.0), kp, ref)
    assert np.all(np.abs(ref - pos0[-1]) < np.abs(err))
    assert np.all(np.abs(ref - pos0[-1]) <= ENCODER_RESOLUTION)


def test_classic_coulomb_friction_option():
    # stribeck_velocity = 0: static 0.25 V, kinetic coulomb_voltage while moving.
    m = MotorParameters(delay=0.0, stribeck_velocity=0.0, coulomb_voltage=0.1)
    cfg = PlantConfig(motor_a=m, motor_b=m, quantise=False, configuration_dependent_tau=False)
    plant = PantographPlant(cfg, DT)
    simulate_open_loop(plant, np.tile([1.0, -1.0], (500, 1)))
    np.testing.assert_allclose(plant.velocity, [1.53 * 0.9, -1.53 * 0.9], rtol=1e-4)
    # Below the kinetic level the motor decelerates to an exact stop.
    simulate_open_loop(plant, np.tile([0.05, -0.05], (500, 1)))
    assert plant.stuck == (True, True)


def test_friction_events_are_exact_whatever_the_step_length():
    # The integration is exact between events, so holding each command over 10 steps of dt/10
    # must reproduce the dt trajectory, through many stick/slip/reversal events.
    m = MotorParameters(asymmetry=0.1, coulomb_voltage=0.05)
    cfg = PlantConfig(motor_a=m, motor_b=m, coupling=0.02, configuration_dependent_tau=False)
    rng = np.random.default_rng(4)
    u = np.repeat(rng.uniform(-0.6, 0.6, size=(60, 2)), 20, axis=0)   # 20 ms blocks
    u += rng.normal(0.0, 0.1, size=u.shape)
    coarse = PantographPlant(cfg, 1e-3)
    fine = PantographPlant(cfg, 1e-4)
    pos_c, _ = simulate_open_loop(coarse, u)
    pos_f, _ = simulate_open_loop(fine, np.repeat(u, 10, axis=0))
    np.testing.assert_allclose(pos_f[::10], pos_c, rtol=1e-9, atol=1e-12)
    assert np.any(np.diff(pos_c[:, 0]) == 0.0) and np.any(np.diff(pos_c[:, 0]) > 0)
    assert np.any(np.diff(pos_c[:, 0]) < 0)
