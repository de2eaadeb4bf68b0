"""Report 5.4.2 / 6.6: the measured disturbance and noise rejection agrees with |S| and |T|.

The measured rejection of the output disturbance and of the measurement noise agrees with |S| and
|T| of the design within the tolerances the main job states.
"""
import math

import numpy as np
import pytest

from pantograph_control import disturbance_response as dr
from pantograph_control.experiments import DISTURBANCE_TOLERANCE, NOISE_FACTOR


def test_sine_amplitude_recovers_a_known_component():
    t = np.linspace(0.0, 4 * math.pi, 4001)
    x = 0.3 * np.sin(2.0 * t + 0.4) + 0.05 * t + 1.0 + 0.01 * np.sin(50 * t)
    assert dr.sine_amplitude(t, x, 2.0) == pytest.approx(0.3, rel=1e-3)


def test_pv_prediction_matches_the_report():
    # report 5.4.2: the disturbance at 0.5 rad/s is reduced to about 4 %
    assert dr.predicted("pv", "derivative").disturbance == pytest.approx(0.04, abs=0.005)


@pytest.mark.parametrize("controller,observer",
                         [("pv", "derivative"), ("state_feedback_lq", "kalman")])
def test_measured_rejection_within_tolerance_of_prediction(controller, observer):
    pred = dr.predicted(controller, observer)
    meas = dr.measured(controller, observer, periods=1)
    assert abs(meas.disturbance - pred.disturbance) <= DISTURBANCE_TOLERANCE
    assert pred.noise / NOISE_FACTOR <= meas.noise <= pred.noise * NOISE_FACTOR
    assert meas.disturbance < 0.1, "the loop must reject most of the slow disturbance"
