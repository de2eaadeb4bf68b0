"""Bench check of the motor signs and of the amplifier gain (``driver --check-signs``).

With the linkage free to move a little, each joint in turn gets a small positive motor voltage
(through the backend, so with the configured ``voltage_signs`` and ``amplifier_gain``) while the
other gets 0 V; the encoder (with the configured ``encoder_signs``) is read back every
``sample_period``. Every design of this stack assumes K > 0: a positive motor voltage raises the
joint angle. So

* the angle rising means the configured signs agree; falling means they do not, and the
  ``voltage_signs`` entry that would agree is the opposite one (the encoder's sign defines which
  way the angle counts, which the kinematics fix: check it by hand, README "Bench procedure");
* the speed w reached in the second half of the pulse estimates the amplifier gain: the motor
  gets g_true / g_configured times the voltage asked, so w = K (V g_true / g_configured - dead
  zone), and ``gain_ratio`` = g_true / g_configured = (w / K + dead zone) / V with the nominal K
  and dead zone. A ratio of 2 or more (or 1/2 or less) is reported as a warning (the plant's own K
  is uncertain by about 20 %, DESIGN section 6, so only gross errors are claimed).

The pulse stops early once the joint moved ``max_excursion`` (the excursion a gain 3x too large
would otherwise reach). Pure logic over the :class:`~pantograph_driver.backend.ServoBackend`
interface; ``sleep`` and ``clock`` are injectable so that it can be tested on a fake card or a
simulated plant without waiting. No ROS import.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from pantograph_common import report

from .backend import JOINT_NAMES, ServoBackend

__all__ = ["JointPulse", "SignCheck", "SignCheckConfig", "run_sign_check", "GAIN_WARN_RATIO"]

#: A measured/assumed speed ratio this far from 1 (either way) is reported as a gain error.
GAIN_WARN_RATIO = 2.0


@dataclass(frozen=True)
class SignCheckConfig:
    """The pulse and the nominal plant it is judged against."""

    #: motor volts [V] (well beyond the 0.25 V dead zone, report 4.2.5)
    pulse_voltage: float = 1.0
    pulse_time: float = 0.2          #: [s] (about 4.5 time constants of 0.044 s)
    #: [s] encoder reads (and card watchdog reloads) during the pulse
    sample_period: float = 0.002
    max_excursion: float = 0.2       #: [rad] the pulse ends early past this
    min_excursion: float = 0.005     #: [rad] less than this (5.7 counts) is "did not move"
    nominal_gain: float = report.GAIN       #: K [rad/(V s)] (report 4.3)
    dead_zone: float = report.DEAD_ZONE_V   #: [V] static friction at rest (report 4.2.5)

    def __post_init__(self) -> None:
        for name in ("pulse_voltage", "pulse_time", "sample_period", "max_excursion",
                     "min_excursion",
                     "nominal_gain"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"sign check: {name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.dead_zone, (int, float)) and math.isfinite(self.dead_zone)
                and self.dead_zone >= 0):
            raise ValueError("sign check: dead_zone must be a finite number >= 0 V, got "
                             f"{self.dead_zone!r}")
        if self.pulse_voltage > 3.0:
            raise ValueError("sign check: pulse_voltage must be at most 3 V (a check, not a "
                             "move), "
                             f"got {self.pulse_voltage!r}")
        if self.pulse_voltage <= self.dead_zone:
            raise ValueError(f"sign check: pulse_voltage {self.pulse_voltage} V does not exceed "
                             "the dead zone "
                             f"{self.dead_zone} V: the joint would not move")
        if self.sample_period >= self.pulse_time:
            raise ValueError("sign check: sample_period must be shorter than pulse_time")
        if self.min_excursion >= self.max_excursion:
            raise ValueError("sign check: min_excursion must be below max_excursion")


@dataclass
class JointPulse:
    """What one joint did under its pulse."""

    joint: str
    volts: float                     #: motor volts applied [V]
    moved: float                     #: angle change over the pulse [rad] (configured encoder sign)
    duration: float                  #: [s] the pulse lasted (shorter if it hit max_excursion)
    speed: float                     #: [rad/s] slope over the second half of the samples
    configured_voltage_sign: float
    implied_voltage_sign: Optional[float]   #: None: the joint did not move
    #: estimated true / configured amplifier gain; None if not moved
    gain_ratio: Optional[float]

    @property
    def agrees(self) -> bool:
        return self.implied_voltage_sign == self.configured_voltage_sign


@dataclass
class SignCheck:
    """The check's result: per joint, the signs it implies and the gain estimate."""

    joints: List[JointPulse]
    amplifier_gain: Optional[float]
    config: SignCheckConfig = field(default_factory=SignCheckConfig)

    @property
    def agrees(self) -> bool:
        """Both joints moved, each the way the configured signs predict."""
        return all(j.agrees for j in self.joints)

    @property
    def implied_voltage_signs(self) -> Tuple[Optional[float], ...]:
        return tuple(j.implied_voltage_sign for j in self.joints)

    @property
    def gain_warnings(self) -> List[str]:
        out = []
        for j in self.joints:
            r = j.gain_ratio
            if r is not None and (r >= GAIN_WARN_RATIO or r <= 1.0 / GAIN_WARN_RATIO):
                implied = (f"about {self.amplifier_gain * r:.2g} V/V" if self.amplifier_gain
                           else f"{r:.2g} x the configured")
                out.append(f"{j.joint}: speed {abs(j.speed):.3g} rad/s under {j.volts:g} V "
                           "implies an amplifier gain "
                           f"{r:.2g} x amplifier_gain {self.amplifier_gain} ({implied}; nominal K "
                           f"{self.config.nominal_gain} rad/(V s), dead zone "
                           f"{self.config.dead_zone:g} V): "
                           "check the VoltPAQ gain switch")
        return out

    def refusal(self) -> Optional[str]:
        """Why the motors must not be enabled with the configured signs, or None."""
        if self.agrees:
            return None
        parts = []
        for j in self.joints:
            if j.implied_voltage_sign is None:
                parts.append(f"{j.joint} did not move ({j.moved:+.4f} rad under {j.volts:g} V): "
                             "amplifier on and enabled, motor cable in, linkage free?")
            elif not j.agrees:
                parts.append(f"{j.joint} moved {j.moved:+.4f} rad under {j.volts:+g} V (K < 0 "
                             "with "
                             f"voltage_signs {j.configured_voltage_sign:+g})")
        implied = self.implied_voltage_signs
        if all(s is not None for s in implied):
            parts.append(f"set quanser.voltage_signs: [{implied[0]:.1f}, {implied[1]:.1f}]")
        return "sign check disagrees with the parameters: " + "; ".join(parts)

    def report(self) -> str:
        gain = ("n/a (simulated plant)" if self.amplifier_gain is None
                else f"{self.amplifier_gain:g} V/V")
        lines = [f"sign check: {self.config.pulse_voltage:g} V pulses of at most "
                 f"{self.config.pulse_time:g} s, "
                 f"amplifier_gain {gain}"]
        for j in self.joints:
            implied = ("did not move" if j.implied_voltage_sign is None
                       else f"implies voltage sign {j.implied_voltage_sign:+.0f}")
            ratio = ("" if j.gain_ratio is None
                     else f", speed {j.speed:+.3g} rad/s: gain {j.gain_ratio:.2f} x configured")
            lines.append(f"  {j.joint}: moved {j.moved:+.4f} rad in {j.duration:.3f} s{ratio}; "
                         f"{implied} "
                         f"(configured {j.configured_voltage_sign:+.0f}): "
                         f"{'agrees' if j.agrees else 'DISAGREES'}")
        lines += [f"  WARNING {w}" for w in self.gain_warnings]
        refusal = self.refusal()
        lines.append(f"  {refusal}; enable refused" if refusal else "  signs agree with the "
                                                                    "parameters")
        return "\n".join(lines)


def _pulse(backend: ServoBackend, joint: int, cfg: SignCheckConfig, sleep: Callable[[float], None],
           clock: Callable[[], float]) -> Tuple[float, float, List[Tuple[float, float]]]:
    volts = np.zeros(2)
    volts[joint] = cfg.pulse_voltage
    zero = np.zeros(2)
    start = float(backend.read_positions()[joint])
    t0 = clock()
    samples: List[Tuple[float, float]] = [(0.0, 0.0)]
    try:
        backend.write_voltages(volts)
        while True:
            sleep(cfg.sample_period)
            backend.kick_watchdog()
            t = clock() - t0
            moved = float(backend.read_positions()[joint]) - start
            samples.append((t, moved))
            if t >= cfg.pulse_time or abs(moved) >= cfg.max_excursion:
                break
    finally:
        backend.write_voltages(zero)  # 0 V whatever happened (a BackendError propagates after it)
    return samples[-1][1], samples[-1][0], samples


def _slope(samples: Sequence[Tuple[float, float]]) -> float:
    """Least-squares speed over the second half of the pulse (past the time constant)."""
    half = samples[len(samples) // 2:]
    if len(half) < 2:
        half = samples[-2:]
    t = np.array([s[0] for s in half])
    y = np.array([s[1] for s in half])
    if np.ptp(t) <= 0:
        return 0.0
    return float(np.polyfit(t, y, 1)[0])


def _sleep(dt: float) -> None:
    """Wall-clock wait of the check on hardware (module level so that a test can replace it)."""
    time.sleep(dt)


def _clock() -> float:
    return time.monotonic()


def run_sign_check(backend: ServoBackend, config: Optional[SignCheckConfig] = None,
                   sleep: Optional[Callable[[float], None]] = None,
                   clock: Optional[Callable[[], float]] = None,
                   settle: float = 0.3) -> SignCheck:
    """Pulse joint A, let it settle ``settle`` s at 0 V, pulse joint B; return the verdict.

    The backend must be open and its motors otherwise idle (the driver runs this before its loop
    starts). 0 V is written after each pulse, also when a read or a write fails (the
    :class:`~pantograph_driver.backend.BackendError` then propagates). ``sleep`` and ``clock``
    default to the wall clock.
    """
    cfg = config or SignCheckConfig()
    sleep = sleep or _sleep
    clock = clock or _clock
    configured = tuple(float(s) for s in getattr(backend, "voltage_signs", (1.0, 1.0)))
    gain = getattr(backend, "amplifier_gain", None)
    joints: List[JointPulse] = []
    for j in range(2):
        if j:
            elapsed = 0.0
            while elapsed < settle:  # let joint A stop before joint B moves (watchdog reloaded)
                sleep(cfg.sample_period)
                backend.kick_watchdog()
                elapsed += cfg.sample_period
        moved, duration, samples = _pulse(backend, j, cfg, sleep, clock)
        if abs(moved) < cfg.min_excursion:
            implied, speed, ratio = None, 0.0, None
        else:
            speed = _slope(samples)
            implied = configured[j] if moved > 0 else -configured[j]
            ratio = (abs(speed) / cfg.nominal_gain + cfg.dead_zone) / cfg.pulse_voltage
        joints.append(JointPulse(JOINT_NAMES[j], cfg.pulse_voltage, moved, duration, speed,
                                 configured[j], implied, ratio))
    return SignCheck(joints, gain, cfg)
