"""The observer node's pure checks of its measurements.

Plausibility bounds and the test for a jump of the angles no motion explains (report section 4.3,
the first-order motor; no ROS import).

Angles in rad, speeds in rad/s, voltages in V, times in s, stamps in ns.
:mod:`pantograph_control.observer_node` is the wiring around it.
"""
from __future__ import annotations

#: Largest plausible applied voltage [V]: beyond the amplifier's reach a message is corrupted.
MAX_VOLTAGE = 100.0
#: The voltage [V] whose no-load speed (gain x V), doubled, bounds how far a joint can move between
#: two samples: the amplifier's +/-10 V. A measured jump beyond it (plus JUMP_MARGIN [rad]) is the
#: plant moved or the encoders re-zeroed, not motion: the observer starts again at the new angles.
VOLTAGE_FOR_SPEED_BOUND = 10.0
JUMP_MARGIN = 0.02
#: A gap between two joint_states beyond which the observer starts again at the new angles [s]
#: (longer than the driver's command watchdog at the stack's rates: 20 ms at 1 kHz, 80 ms at
#: 250 Hz).
MEASUREMENT_GAP = 0.25


def impossible_jump(stamp: int, p0: float, p1: float, last, last_ns: int | None, period_ns: int,
                    estimated_velocity, measured_speed, models) -> bool:
    """Return whether the angles moved further since the last sample than the motors can.

    Return whether the angles (``p0``, ``p1``) moved further since the last sample (``last``,
    stamped ``last_ns``) than the motors (``models``) can.

    Each joint from its speed |v| (the estimate's, or the last two samples' where larger): twice
    the lesser of the no-load speed (gain K x VOLTAGE_FOR_SPEED_BOUND) over the time dt between
    the stamps (at least ``period_ns``) and what the first-order motor (report 4.3) reaches from
    |v| at that voltage, |v| dt + (K V + |v|) dt^2 / (2 tau); plus JUMP_MARGIN for quantisation
    and noise. From rest the second bound is the one that counts over a few missed ticks: a plant
    moved by sim/reset while the observer missed joint_states (a starved process) is not read as
    motion.
    """
    if last is None or last_ns is None:
        return False
    dt = max(stamp - last_ns, period_ns) * 1e-9
    # the estimate's speed, or the measured one where it is larger (an estimate fed voltages
    # that do not explain the motion lags it)
    speeds = [max(abs(e), d) for e, d in zip(estimated_velocity, measured_speed)]
    for moved, speed, m in zip((p0 - last[0], p1 - last[1]), speeds, models):
        reach = (speed * dt
                 + 0.5 * (m.gain * VOLTAGE_FOR_SPEED_BOUND + speed) / m.time_constant * dt * dt)
        if abs(moved) > 2.0 * min(m.gain * VOLTAGE_FOR_SPEED_BOUND * dt, reach) + JUMP_MARGIN:
            return True
    return False
