"""The shipped Kalman + LQ loop on a joint ramp: no offset held along a line (issue 17 item 5).

Plant core (pantograph_sim.plant: 0.25 V static friction on its Stribeck branch, 10 ms delay,
4096-count encoder) + the observer and the law as the nodes build them at 500 Hz
(configuration.LoopSettings), one sample of computation delay (pantograph_common.loop.run_loop).
Each joint ramps at a constant speed above the friction's Stribeck velocity (0.1 rad/s), after a
0.1 s start from rest: the break-away leaves an error there, which the integrator must remove
while the reference moves (``integrator_deadband_tracking``); a deadband frozen integrator kept it
for the whole line (1.8 mrad RMS, 0.3 mm at the tip). Below the Stribeck velocity the loop
stick-slips (a known limit, strict xfail: it shows when fixed).
"""
import numpy as np
import pytest

from pantograph_common.loop import observer_controller_law, run_loop
from pantograph_control.configuration import (LoopSettings, build_linear_controller,
                                              build_observer)
from pantograph_sim.plant import PantographPlant, PlantConfig

RATE = 500.0
TS = 1.0 / RATE
START = (0.3, 0.05)  # rad, near the main job's CNC poses
T_START, T_ACC = 0.2, 0.1  # s


def _ramp(speed: np.ndarray, t: float):
    """Return q, q', q'' (rad, rad/s, rad/s^2) of a ramp at ``speed`` from rest at T_START."""
    tt = t - T_START
    q0 = np.array(START)
    if tt <= 0.0:
        return q0, np.zeros(2), np.zeros(2)
    acc = speed / T_ACC
    if tt < T_ACC:
        return q0 + 0.5 * acc * tt * tt, acc * tt, acc
    return q0 + 0.5 * speed * T_ACC + speed * (tt - T_ACC), speed.copy(), np.zeros(2)


def _tracking_error(speed, duration: float = 2.0, settle: float = 1.0) -> np.ndarray:
    """Return the RMS of reference - true angle per joint [rad] after ``settle`` s."""
    settings = LoopSettings(rate=RATE, observer_params={"q": 50.0, "r": 0.1})
    controller, observer = build_linear_controller(settings), build_observer(settings)
    plant = PantographPlant(PlantConfig(), TS)
    plant.reset(START)
    observer.reset(START)
    controller.reset(START)
    speed = np.asarray(speed, float)

    def reference(k):
        return _ramp(speed, k * TS)

    errors = []

    def record(k, y, applied, command):
        if k * TS >= settle:
            errors.append(reference(k)[0] - plant.position)

    run_loop(plant, observer_controller_law(observer, controller, reference),
             int(duration / TS), on_tick=record)
    return np.sqrt(np.mean(np.square(errors), axis=0))


@pytest.mark.parametrize("speed", [0.2, 0.3])
def test_kalman_lq_ramp_leaves_no_offset(speed):
    """Above the Stribeck branch the ramp is tracked to a few hundredths of a count."""
    rms = _tracking_error((speed, -speed))
    assert np.all(rms < 0.2e-3), rms  # rad (one count: 1.53 mrad)


@pytest.mark.xfail(strict=True, reason=(
    "on the friction's falling branch (below 0.1 rad/s, open-loop pole (K slope - 1) / tau = "
    "+64 rad/s) the joint stick-slips at the encoder's count rate: 0.8-0.9 mrad RMS at 0.03-0.1 "
    "rad/s; with the true state and the state predicted over the 12 ms dead time it is 0"))
@pytest.mark.parametrize("speed", [0.06])
def test_kalman_lq_ramp_on_the_stribeck_branch(speed):
    """A ramp on the Stribeck branch is not tracked to a fraction of a count (a known limit)."""
    rms = _tracking_error((speed, -speed))
    assert np.all(rms < 0.3e-3), rms
