"""pantograph_common.loop: the stack's timing (DESIGN 3).

On a plant that records what it is given.
"""
import numpy as np
import pytest

from pantograph_common.loop import SubStepped, clip_to, observer_controller_law, run_loop


class Counter:
    """y = number of steps taken; records the voltages it was stepped with."""

    def __init__(self):
        self.steps, self.inputs = 0, []

    def step(self, u):
        self.steps += 1
        self.inputs.append(np.array(u, dtype=float))

    def measure(self):
        return np.array([self.steps, -self.steps], dtype=float)


def test_the_command_of_tick_k_acts_over_tick_k_plus_1():
    plant, seen = Counter(), []

    def law(k, y, applied):
        seen.append((k, y.copy(), applied.copy()))
        return 100.0 * y + 7.0  # a command that names the measurement it answers

    last = run_loop(plant, law, 4, initial=(1.0, 2.0))
    assert [int(y[0]) for _, y, _ in seen] == [0, 1, 2, 3]  # y_k after k steps
    np.testing.assert_array_equal(seen[0][2], [1.0, 2.0])  # tick 0 applies the initial command
    for k in range(1, 4):  # tick k applies the command computed from y_{k-1}
        np.testing.assert_array_equal(seen[k][2], 100.0 * seen[k - 1][1] + 7.0)
    assert plant.steps == 3  # the plant advanced from tick 0 to tick 3
    np.testing.assert_array_equal(plant.inputs[-1], seen[2][2])
    np.testing.assert_array_equal(last, 100.0 * seen[3][1] + 7.0)


def test_actuator_finish_and_on_tick():
    plant, ticks = Counter(), []
    run_loop(plant, lambda k, y, a: [50.0, -50.0], 3, actuate=clip_to(10.0), finish=True,
             on_tick=lambda k, y, a, c: ticks.append((k, a.copy(), c.copy())))
    assert plant.steps == 3  # finish: the last tick is simulated too
    np.testing.assert_array_equal(ticks[1][1], [10.0, -10.0])
    np.testing.assert_array_equal(ticks[1][2], [50.0, -50.0])


def test_sub_stepped_plant_and_bad_sub():
    inner, after = Counter(), []
    plant = SubStepped(inner, 5, lambda p: after.append(p.steps))
    run_loop(plant, lambda k, y, a: y, 3)
    assert inner.steps == 10 and after == list(range(1, 11))
    with pytest.raises(ValueError, match="sub"):
        SubStepped(inner, 0)


def test_observer_controller_law_passes_the_measurement_to_a_measuring_controller():
    class Est:
        position, velocity = np.array([9.0, 9.0]), np.array([0.5, 0.5])

    class Obs:
        def update(self, y, applied):
            return Est()

    class Ctrl:
        uses_measurement = True

        def compute(self, r, rv, ra, position, velocity):
            return np.asarray(position) + velocity

    law = observer_controller_law(Obs(), Ctrl(), lambda k: (0, 0, 0))
    np.testing.assert_array_equal(law(0, np.array([1.0, 2.0]), np.zeros(2)), [1.5, 2.5])
    Ctrl.uses_measurement = False
    law = observer_controller_law(Obs(), Ctrl(), lambda k: (0, 0, 0))
    np.testing.assert_array_equal(law(0, np.array([1.0, 2.0]), np.zeros(2)), [9.5, 9.5])
