"""The simulated backend's mismatch parameters (issue 14 item 4).

Coulomb friction while moving, the Stribeck velocity and the pose-dependent tau reach the plant
(``sim.*`` parameters).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from pantograph_sim.plant import TAU_REDUCTION_AT_LIMIT
from pantograph_sim.sim_backend import SimBackend


def steady_speed(backend: SimBackend, volts: float, seconds: float = 0.6) -> np.ndarray:
    backend.open()
    for _ in range(round(seconds / backend.period)):
        backend.write_voltages(np.array([volts, volts]))
        backend.advance(backend.period)
    return backend.plant.velocity


def test_defaults_are_the_bench():
    backend = SimBackend()
    for motor in (backend.config.motor_a, backend.config.motor_b):
        assert motor.coulomb_voltage == 0.0 and motor.stribeck_velocity == 0.1
    assert backend.config.tau_reduction_at_limit == TAU_REDUCTION_AT_LIMIT


def test_coulomb_friction_while_moving_lowers_the_speed_per_joint():
    # at speed the motor sees V - V_c: omega = K (V - V_c)
    backend = SimBackend(period=0.001, coulomb_voltage=(0.15, 0.05), stribeck_velocity=(0.05, 0.2))
    assert (backend.config.motor_a.coulomb_voltage,
            backend.config.motor_b.coulomb_voltage) == (0.15, 0.05)
    assert (backend.config.motor_a.stribeck_velocity,
            backend.config.motor_b.stribeck_velocity) == (0.05, 0.2)
    speed = steady_speed(backend, 1.0)
    assert speed == pytest.approx([1.53 * 0.85, 1.53 * 0.95], rel=1e-3)
    assert steady_speed(SimBackend(period=0.001), 1.0) == pytest.approx([1.53, 1.53], rel=1e-3)


def test_pose_dependent_tau_reduction_reaches_the_plant():
    backend = SimBackend(period=0.001, tau_reduction_at_limit=0.3,
                         initial_position=(math.radians(45.0), 0.0))
    backend.open()
    assert backend.plant.time_constants == pytest.approx([0.0439 * 0.7] * 2)
    off = SimBackend(period=0.001, configuration_dependent_tau=False, tau_reduction_at_limit=0.3,
                     initial_position=(math.radians(45.0), 0.0))
    off.open()
    assert off.plant.time_constants == pytest.approx([0.0439] * 2)


@pytest.mark.parametrize("kwargs, field", [
    (dict(coulomb_voltage=(0.3, 0.0)), "coulomb_voltage"),   # above the 0.25 V static friction
    (dict(coulomb_voltage=(-0.1, 0.0)), "coulomb_voltage"),
    (dict(stribeck_velocity=(0.1, -1.0)), "stribeck_velocity"),
    (dict(tau_reduction_at_limit=1.0), "tau_reduction_at_limit"),
])
def test_invalid_mismatch_parameters_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SimBackend(**kwargs)
