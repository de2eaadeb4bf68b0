"""The configuration of the simulated two-servo plant.

For :class:`~pantograph_sim.plant.PantographPlant`: each servo's parameters, the encoder,
measurement noise, coupling and the configuration-dependent time constant of report Table 3; the
check of a pair of joint values. Units: rad, rad/s, V, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pantograph_common import report
from pantograph_common.model import check_real as _check_real

from .motor import MotorParameters

__all__ = ["ENCODER_RESOLUTION", "PlantConfig", "TAU_REDUCTION_AT_LIMIT"]

ENCODER_RESOLUTION = report.ENCODER_RESOLUTION  # rad (0.0879 deg)

# Table 3: tau at the limit configurations (a motor at +/-45 deg, or (-30, 30) deg) falls to
# 0.034-0.039 s from the 4.3 value. Least-squares fit of tau/tau0 = 1 - r s with
# s = min(1, (theta_A^2 + theta_B^2) / (45 deg)^2) over the six rows (tau0 of the working motor
# from Tables 1-2): r = 0.165 ("about -15 %").
TAU_REDUCTION_AT_LIMIT = 0.165


@dataclass(frozen=True)
class PlantConfig:
    """Configuration of the two-servo plant. Defaults match the report's bench.

    Attributes:
        motor_a, motor_b: each servo's parameters (default: the 4.3 model, dead zone 0.25 V,
            delay 0.01 s, |V| <= 10 V, for both).
        encoder_counts: encoder counts per revolution (4096 on the SRV02).
        quantise: quantise the measured angle to 2 pi / encoder_counts (on: the bench's only
            measurement error).
        measurement_noise_std: Gaussian noise on the measured angle [rad]. Default 0: the bench
            measures with a digital encoder, whose error is the quantisation.
        coupling: fraction of one motor's drive voltage (torque) felt by the other through the
            linkage (Table 4 found parameter changes under 5 %, i.e. |coupling| <= 0.05; a fit to
            Table 4 gives about +0.003, indistinguishable from 0, and 4.3 treats the motors as
            decoupled: default 0).
        configuration_dependent_tau: tau falls with the distance from the home configuration as in
            Table 3: tau = tau0 (1 - r min(1, (theta_A^2 + theta_B^2) / limit_angle^2)). On by
            default (the bench has it); K and d do not change (Table 3).
        tau_reduction_at_limit: r above (Table 3 fit: 0.165).
        limit_angle: angle [rad] at which the reduction is complete (45 deg, Table 3).
        seed: seed of the measurement noise (deterministic for a seed).
    """

    motor_a: MotorParameters = field(default_factory=MotorParameters)
    motor_b: MotorParameters = field(default_factory=MotorParameters)
    encoder_counts: int = report.ENCODER_COUNTS_PER_REV
    quantise: bool = True
    measurement_noise_std: float = 0.0
    coupling: float = 0.0
    configuration_dependent_tau: bool = True
    tau_reduction_at_limit: float = TAU_REDUCTION_AT_LIMIT
    limit_angle: float = math.radians(45.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("motor_a", "motor_b"):
            if not isinstance(getattr(self, name), MotorParameters):
                raise ValueError(f"{name} must be a MotorParameters, got {getattr(self, name)!r}")
        ec = self.encoder_counts
        if isinstance(ec, bool) or not isinstance(ec, (int, np.integer)) or ec < 1:
            raise ValueError(f"encoder_counts must be a positive integer, got {ec!r}")
        object.__setattr__(self, "encoder_counts", int(ec))
        for name in ("quantise", "configuration_dependent_tau"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        noise = _check_real("measurement_noise_std", self.measurement_noise_std, low=0.0)
        object.__setattr__(self, "measurement_noise_std", noise)
        object.__setattr__(self, "coupling",
                           _check_real("coupling", self.coupling, low=-0.05, high=0.05))
        object.__setattr__(self, "tau_reduction_at_limit",
                           _check_real("tau_reduction_at_limit", self.tau_reduction_at_limit,
                                       low=0.0, high=1.0, high_open=True))
        object.__setattr__(self, "limit_angle",
                           _check_real("limit_angle", self.limit_angle, low=0.0, low_open=True))
        sd = self.seed
        if isinstance(sd, bool) or not isinstance(sd, (int, np.integer)) or sd < 0:
            raise ValueError(f"seed must be a non-negative integer, got {sd!r}")
        object.__setattr__(self, "seed", int(sd))

    @property
    def encoder_resolution(self) -> float:
        """One encoder count [rad]."""
        return 2.0 * math.pi / self.encoder_counts

    @classmethod
    def ideal(cls, motor: MotorParameters | None = None, **kwargs: Any) -> "PlantConfig":
        """Return the linear model only.

        No friction, delay, quantisation, coupling or tau variation.

        ``motor`` (default: the 4.3 model) is used for both servos, with delay and friction
        removed; ``kwargs`` override PlantConfig fields.
        """
        m = replace(motor or MotorParameters(), delay=0.0, dead_zone=0.0, coulomb_voltage=0.0,
                    asymmetry=0.0)
        kw: dict[str, Any] = dict(motor_a=m, motor_b=m, quantise=False,
                                  configuration_dependent_tau=False, coupling=0.0)
        kw.update(kwargs)
        return cls(**kw)

    def with_motors(self, **changes: Any) -> "PlantConfig":
        """Return a copy with the same MotorParameters changes applied to both motors."""
        return replace(self, motor_a=replace(self.motor_a, **changes),
                       motor_b=replace(self.motor_b, **changes))



def _parse_pair(name: str, value: Any) -> tuple[float, float]:
    """Two finite floats from a length-2 sequence / shape-(2,) array, else ValueError."""
    tv = type(value)
    # Fast paths (the step loop's hot spot): a pair of floats, or a float/int array of shape (2,).
    if tv is tuple or tv is list:
        if len(value) == 2:
            a, b = value
            if type(a) is float and type(b) is float:
                if math.isfinite(a) and math.isfinite(b):
                    return a, b
                raise ValueError(f"{name} must be finite, got ({a!r}, {b!r})")
    elif tv is np.ndarray and value.shape == (2,) and value.dtype.kind in "fiu":
        a, b = value.tolist()
        if math.isfinite(a) and math.isfinite(b):
            return float(a), float(b)
        raise ValueError(f"{name} must be finite, got ({a!r}, {b!r})")
    return _parse_pair_slow(name, value)


def _parse_pair_slow(name: str, value: Any) -> tuple[float, float]:
    if isinstance(value, np.ndarray):
        if value.shape != (2,):
            raise ValueError(f"{name} must have shape (2,), got shape {value.shape}")
        if value.dtype.kind not in "fiu":
            raise ValueError(f"{name} must be real numbers, got dtype {value.dtype}")
        a, b = (float(x) for x in value.tolist())
    else:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
            raise ValueError(f"{name} must be a sequence of 2 numbers, got {value!r}")
        if len(value) != 2:
            raise ValueError(f"{name} must have 2 elements (servo_a, servo_b), got {len(value)}")
        a, b = value[0], value[1]
        for x in (a, b):
            if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name} must contain real numbers, got {value!r}")
        a, b = float(a), float(b)
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite, got ({a!r}, {b!r})")
    return a, b

