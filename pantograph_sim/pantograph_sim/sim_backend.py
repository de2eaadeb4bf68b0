"""The simulated servo backend: the plant model behind the driver's ServoBackend interface.

``ros2 run pantograph_sim simulator`` is the servo driver node with this backend, so topics,
services, parameters and safety are the hardware's (DESIGN section 2). The constructor's keyword
arguments become the node's ``sim.*`` parameters; their defaults are the report's bench
(identified model of 4.3, dead zone, 10 ms delay, encoder quantisation; PlantConfig).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from pantograph_common import report
from pantograph_driver.backend import BackendError, ServoBackend

from .disturbance import Disturbance
from .motor import MotorParameters
from .plant import TAU_REDUCTION_AT_LIMIT, PantographPlant, PlantConfig


class SimBackend(ServoBackend):
    """Both servos simulated by :class:`PantographPlant`; see the module docstring.

    Per-motor parameters come as (servo_a, servo_b) pairs: gain [rad/s/V], time_constant [s],
    delay [s], dead_zone [V] (static friction at rest), asymmetry [-], coulomb_voltage [V]
    (friction while moving, at most dead_zone), stribeck_velocity [rad/s] (where friction has
    fallen from dead_zone to coulomb_voltage); see :class:`~pantograph_sim.motor.MotorParameters`
    (report 4.2.5,
    4.4.2). ``tau_reduction_at_limit`` [-] is the plant's pose-dependent tau (Table 3, used while
    ``configuration_dependent_tau``): tau falls by this fraction at 45 deg from home.
    ``initial_position`` [rad] is the pose at open().
    """

    name = "sim"
    simulated = True

    def __init__(
        self,
        period: float = 0.002,
        gain: tuple[float, float] = (report.GAIN, report.GAIN),
        time_constant: tuple[float, float] = (report.TIME_CONSTANT, report.TIME_CONSTANT),
        delay: tuple[float, float] = (report.DELAY, report.DELAY),
        dead_zone: tuple[float, float] = (report.DEAD_ZONE_V, report.DEAD_ZONE_V),
        asymmetry: tuple[float, float] = (0.0, 0.0),
        coulomb_voltage: tuple[float, float] = (report.COULOMB_VOLTAGE_V,
                                                report.COULOMB_VOLTAGE_V),
        stribeck_velocity: tuple[float, float] = (report.STRIBECK_VELOCITY,
                                                  report.STRIBECK_VELOCITY),
        voltage_limit: float = report.VOLTAGE_LIMIT_V,
        encoder_counts: int = report.ENCODER_COUNTS_PER_REV,
        quantise: bool = True,
        measurement_noise_std: float = 0.0,
        coupling: float = 0.0,
        configuration_dependent_tau: bool = True,
        tau_reduction_at_limit: float = TAU_REDUCTION_AT_LIMIT,
        seed: int = 0,
        initial_position: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        motors = [
            MotorParameters(gain=gain[i], time_constant=time_constant[i], delay=delay[i],
                            dead_zone=dead_zone[i], voltage_limit=voltage_limit,
                            asymmetry=asymmetry[i],
                            coulomb_voltage=coulomb_voltage[i],
                            stribeck_velocity=stribeck_velocity[i])
            for i in range(2)
        ]
        self.config = PlantConfig(
            motor_a=motors[0], motor_b=motors[1], encoder_counts=encoder_counts, quantise=quantise,
            measurement_noise_std=measurement_noise_std, coupling=coupling,
            configuration_dependent_tau=configuration_dependent_tau,
            tau_reduction_at_limit=tau_reduction_at_limit, seed=seed,
        )
        self.period = float(period)
        self.initial_position = tuple(float(v) for v in initial_position)
        self.plant: PantographPlant | None = None
        self._volts = np.zeros(2)

    def open(self) -> None:
        self.plant = PantographPlant(self.config, self.period)
        self.plant.reset(self.initial_position)

    def close(self) -> None:
        self._volts[:] = 0.0

    def _require_open(self) -> PantographPlant:
        if self.plant is None:
            raise BackendError("simulated backend used before open()", call="SimBackend")
        return self.plant

    def read_positions(self) -> np.ndarray:
        return self._require_open().measure()

    def write_voltages(self, volts: np.ndarray) -> None:
        self._volts[:] = volts

    def advance(self, dt: float) -> None:
        plant = self._require_open()
        if abs(dt - plant.dt) > 1e-12:
            raise ValueError(f"the simulated plant steps by {plant.dt} s, asked to advance {dt} s")
        plant.step(self._volts)

    def zero_encoders(self) -> None:
        self._require_open().zero_encoders()

    # ------------------------------------------------------------ simulator-only services
    def reset(self, position: tuple[float, float]) -> None:
        """Put both motors at rest at ``position`` [rad] (sim/reset)."""
        self._volts[:] = 0.0
        self._require_open().reset(position)

    def set_disturbance(self, disturbance: Disturbance | None) -> None:
        """Inject (or clear, with None) disturbances and noise.

        sim/set_disturbance; report 5.4.2.
        """
        plant = self._require_open()
        if disturbance is None or disturbance.is_empty:
            plant.clear_disturbance()
        else:
            plant.set_disturbance(disturbance)

    def with_config(self, **changes) -> PlantConfig:
        return replace(self.config, **changes)
