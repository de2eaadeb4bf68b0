"""model.DeadTimePredictor against the linear plant itself (report 4.3's model, exact ZOH).

The state of each joint when the next command acts, from the voltages already applied.
"""
import numpy as np
import pytest

from pantograph_control.model import DeadTimePredictor, ServoModel

TS = 0.001


def simulate(model: ServoModel, voltages: np.ndarray) -> np.ndarray:
    """Return the states [theta, omega] at every tick of the delayed linear plant, from rest.

    Under ``voltages`` (applied at each tick, ZOH).
    """
    dm = model.delayed(TS, model.delay)
    x = np.zeros(2)
    out = [x.copy()]
    for k in range(1, len(voltages) + 1):
        u0 = voltages[k - 1 - dm.n_delay] if k - 1 - dm.n_delay >= 0 else 0.0
        u1 = voltages[k - 2 - dm.n_delay] if k - 2 - dm.n_delay >= 0 else 0.0
        x = dm.phi @ x + dm.gamma0[:, 0] * u0 + dm.gamma1[:, 0] * u1
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("delay", [0.01, 0.0035, 0.0])
def test_prediction_equals_the_plant_one_tick_and_the_delay_ahead(delay):
    models = (ServoModel(delay=delay), ServoModel(gain=1.4, time_constant=0.04, delay=delay))
    predictor = DeadTimePredictor(models, TS)
    n = [int(np.floor(m.delay / TS + 1e-9)) for m in models]
    assert predictor.lead == pytest.approx([(k + 1) * TS for k in n])
    rng = np.random.default_rng(1)
    volts = rng.uniform(-5.0, 5.0, (400, 2))
    truth = [simulate(m, volts[:, j]) for j, m in enumerate(models)]
    for k in range(300):
        predictor.push(volts[k])
        if k < 20:
            continue
        position = [truth[0][k, 0], truth[1][k, 0]]
        velocity = [truth[0][k, 1], truth[1][k, 1]]
        pos, vel = predictor.predict(position, velocity)
        for j in range(2):
            ahead = truth[j][k + 1 + n[j]]
            assert pos[j] == pytest.approx(ahead[0], abs=1e-12)
            assert vel[j] == pytest.approx(ahead[1], abs=1e-10)


def test_a_lost_tick_holds_the_voltage_before_it():
    predictor = DeadTimePredictor((ServoModel(), ServoModel()), TS)
    held = DeadTimePredictor((ServoModel(), ServoModel()), TS)
    for v in ([1.0, -1.0], [2.0, 0.5]):
        predictor.push(v)
        held.push(v)
    predictor.push([3.0, 3.0], ticks=3)  # two estimates lost: 2.0/0.5 held over them
    for v in ([2.0, 0.5], [2.0, 0.5], [3.0, 3.0]):
        held.push(v)
    assert predictor.predict((0.1, 0.2), (0.0, 1.0)) == held.predict((0.1, 0.2), (0.0, 1.0))
