"""pantograph_sim: plant model of the Quanser 2-DOF pantograph's servos (pure core, no ROS).

The ROS parts (simulator backend, node) live in their own modules and are not imported here.
"""

from .disturbance import Disturbance, Sinusoid
from .motor import MotorParameters, identified_motor_parameters, nominal_motor_parameters
from .plant import (ENCODER_RESOLUTION, TAU_REDUCTION_AT_LIMIT, PantographPlant, PlantConfig,
                    simulate_open_loop)

__all__ = [
    "Disturbance",
    "Sinusoid",
    "MotorParameters",
    "identified_motor_parameters",
    "nominal_motor_parameters",
    "ENCODER_RESOLUTION",
    "TAU_REDUCTION_AT_LIMIT",
    "PantographPlant",
    "PlantConfig",
    "simulate_open_loop",
]
