"""The lab report's numbers that the model, the designs and the simulator are built from.

Pure data, no ROS. Source: ``reference/pantograph_lab_report.txt``; section and table numbers are
the report's. Units: V, s, rad, rad/s/V; deg where a column says so. Every other module takes
these values from here (directly or through :mod:`pantograph_common.model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "GAIN",
    "TIME_CONSTANT",
    "DELAY",
    "FINAL_MODEL",
    "NOMINAL_MODEL",
    "IDENTIFIED_A",
    "IDENTIFIED_B",
    "DEAD_ZONE_V",
    "COULOMB_VOLTAGE_V",
    "STRIBECK_VELOCITY",
    "VOLTAGE_LIMIT_V",
    "ENCODER_COUNTS_PER_REV",
    "ENCODER_RESOLUTION",
    "SRV02Datasheet",
    "TABLE_1_MOTOR_A",
    "TABLE_2_MOTOR_B",
    "TABLE_3_LIMIT_CONFIGURATIONS",
    "TABLE_4_BOTH_MOTORS",
]

# Final identified model (4.3): G(s) = K e^{-d s} / (s (tau s + 1)).
GAIN = 1.53                 #: K [rad/(V s)] (4.3)
TIME_CONSTANT = 0.0439      #: tau [s] (4.3)
DELAY = 0.01                #: input delay d [s] (4.2.2-4.3)
FINAL_MODEL = (GAIN, TIME_CONSTANT, DELAY)
#: Nominal model as printed in 4.1 (K, tau rounded from the data sheet; no delay).
NOMINAL_MODEL = (1.53, 0.043, 0.0)
# Averages the report sets from Tables 1-2 (K rad/s/V, tau s, d s).
IDENTIFIED_A = (1.534, TIME_CONSTANT, DELAY)
IDENTIFIED_B = (1.535, 0.0437, DELAY)

DEAD_ZONE_V = 0.25          #: 4.2.5: no start from rest for |V| < 0.25 V (static friction)
#: Kinetic friction at speed as a voltage [V]: Tables 1-2 give the same K from 0.6 V to 1.5 V.
COULOMB_VOLTAGE_V = 0.0
#: Speed [rad/s] at which friction has fallen from the dead zone to the Coulomb level (the
#: simulator's Stribeck curve; chosen, not reported: closed loops then stop short as on the bench).
STRIBECK_VELOCITY = 0.1
VOLTAGE_LIMIT_V = 10.0      #: 4.3 / 7.2: |V| <= 10 V (amplifier)
ENCODER_COUNTS_PER_REV = 4096   #: 4.1: 1024 lines, X4 decoding
ENCODER_RESOLUTION = 2.0 * math.pi / ENCODER_COUNTS_PER_REV   #: one count [rad] (0.0879 deg)


@dataclass(frozen=True)
class SRV02Datasheet:
    """SRV02 physical parameters as used in report 4.1 (SRV02 user manual values).

    Attributes (SI): gear_ratio K_g [-], gearbox_efficiency eta_g [-], torque_constant k_t
    [N m/A], motor_efficiency eta_m [-], armature_resistance R_m [ohm], back_emf_constant
    k_m [V s/rad], viscous_damping B_eq [N m s/rad] and inertia J_eq [kg m^2] at the load.
    """

    gear_ratio: float = 70.0
    gearbox_efficiency: float = 0.9
    torque_constant: float = 7.68e-3
    motor_efficiency: float = 0.69
    armature_resistance: float = 2.6
    back_emf_constant: float = 7.68e-3
    viscous_damping: float = 0.015
    inertia: float = 3.59e-3

    @property
    def a_m(self) -> float:
        """A_m = K_g eta_g k_t eta_m / R_m [N m/V] (report 4.1: 0.1284)."""
        return (self.gear_ratio * self.gearbox_efficiency * self.torque_constant
                * self.motor_efficiency / self.armature_resistance)

    @property
    def b_tot(self) -> float:
        """B_tot = B_eq + K_g^2 eta_g k_t eta_m k_m / R_m [N m s/rad] (report 4.1: 0.084)."""
        return self.viscous_damping + (self.gear_ratio ** 2 * self.gearbox_efficiency
                                       * self.torque_constant * self.motor_efficiency
                                       * self.back_emf_constant / self.armature_resistance)

    @property
    def gain(self) -> float:
        """K = A_m / B_tot [rad/s/V] (report 4.1: 1.53)."""
        return self.a_m / self.b_tot

    @property
    def time_constant(self) -> float:
        """Tau = J_eq / B_tot [s] (report 4.1: 0.043)."""
        return self.inertia / self.b_tot


# Table 1 (4.2.2), motor A, other motor at 0: (square-wave amplitude V, K, tau s, d s).
TABLE_1_MOTOR_A: tuple[tuple[float, float, float, float], ...] = (
    (1.0, 1.534, 0.046, 0.01),
    (1.0, 1.718, 0.043, 0.01),
    (0.6, 1.533, 0.044, 0.01),
    (0.6, 1.406, 0.042, 0.01),
    (0.6, 1.483, 0.042, 0.01),
    (0.6, 1.534, 0.044, 0.01),
    (1.5, 1.533, 0.046, 0.01),
)

# Table 2 (4.2.3), motor B, other motor at 0.
TABLE_2_MOTOR_B: tuple[tuple[float, float, float, float], ...] = (
    (1.0, 1.533, 0.046, 0.01),
    (1.0, 1.533, 0.044, 0.01),
    (0.6, 1.534, 0.043, 0.01),
    (0.6, 1.534, 0.041, 0.01),
    (1.5, 1.482, 0.046, 0.01),
    (1.5, 1.597, 0.042, 0.01),
)

# Table 3 (4.2.4): (theta_A deg, theta_B deg, working motor, amplitude V, K, tau s, d s).
TABLE_3_LIMIT_CONFIGURATIONS: tuple[tuple[float, float, str, float, float, float, float], ...] = (
    (-45.0, 0.0, "a", 0.6, 1.533, 0.037, 0.01),
    (45.0, 0.0, "a", 0.6, 1.533, 0.039, 0.01),
    (0.0, -45.0, "b", 0.6, 1.533, 0.036, 0.01),
    (0.0, 45.0, "b", 0.6, 1.533, 0.034, 0.01),
    (-30.0, 30.0, "a", 0.4, 1.534, 0.036, 0.01),
    (30.0, -30.0, "b", 0.4, 1.534, 0.039, 0.01),
)

# Table 4 (4.2.4), both motors at once from (0, 0):
# (amplitude A V, amplitude B V, K_A, tau_A, d_A, K_B, tau_B, d_B).
TABLE_4_BOTH_MOTORS: tuple[tuple[float, ...], ...] = (
    (0.6, 0.6, 1.541, 0.0432, 0.01, 1.543, 0.0433, 0.01),
    (0.6, 1.2, 1.538, 0.0431, 0.01, 1.533, 0.0439, 0.01),
    (1.2, 0.6, 1.543, 0.0429, 0.01, 1.541, 0.0437, 0.01),
)
