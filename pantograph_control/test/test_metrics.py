"""Step and tracking metrics against analytic responses."""
import math

import numpy as np
import pytest

from pantograph_control.metrics import step_metrics, total_variation, tracking_metrics


def first_order(t, tau=0.1, gain=1.0):
    return gain * (1.0 - np.exp(-t / tau))


def test_first_order_step():
    t = np.linspace(0, 1.5, 150001)
    m = step_metrics(t, first_order(t), 1.0)
    assert m.rise_time == pytest.approx(0.1 * math.log(9), abs=1e-4)
    assert m.settling_time == pytest.approx(0.1 * math.log(100), abs=1e-4)
    assert m.overshoot == 0.0
    assert abs(m.steady_state_error) < 1e-5
    assert m.step == 1.0


def test_second_order_overshoot_and_peak():
    z, wn = 0.5, 10.0
    wd = wn * math.sqrt(1 - z * z)
    t = np.linspace(0, 3, 300001)
    y = 0.3 * (1 - np.exp(-z * wn * t)
               * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t)))
    m = step_metrics(t, y, 0.3)
    assert m.overshoot == pytest.approx(100 * math.exp(-math.pi * z / math.sqrt(1 - z * z)),
                                        abs=1e-3)
    assert m.peak_time == pytest.approx(math.pi / wd, abs=1e-4)
    assert m.peak == pytest.approx(0.3 * (1 + m.overshoot / 100), rel=1e-6)
    # settling: the envelope bound is an upper bound of the 1 % time
    assert m.settling_time <= math.log(100 / math.sqrt(1 - z * z)) / (z * wn) + 1e-3


def test_negative_step_offset_start_and_steady_error():
    t = np.linspace(0, 1, 10001)
    y = 0.2 - first_order(t, 0.05, 0.39)  # from 0.2 to -0.19, target -0.2
    m = step_metrics(t, y, -0.2)
    assert m.step == pytest.approx(-0.4)
    assert m.steady_state_error == pytest.approx(-0.01, abs=1e-6)
    assert math.isinf(m.settling_time)  # 0.01 off = 2.5 % of the step: never within 1 %
    m2 = step_metrics(t, y, -0.2, band=0.05)
    assert math.isfinite(m2.settling_time)


def test_step_time_and_dict():
    t = np.linspace(0, 1, 1001)
    y = np.where(t < 0.2, 0.0, first_order(np.clip(t - 0.2, 0, None)))
    m = step_metrics(t, y, 1.0, t_step=0.2)
    assert m.settling_time == pytest.approx(0.1 * math.log(100), abs=2e-3)
    d = m.as_dict()
    assert set(d) >= {"rise_time", "overshoot", "settling_time", "steady_state_error"}


def test_bad_input():
    with pytest.raises(ValueError):
        step_metrics([0, 1], [0, 1, 2], 1.0)
    with pytest.raises(ValueError):
        step_metrics([0, 0], [0, 1], 1.0)
    with pytest.raises(ValueError):
        step_metrics([0, 1], [0, 1], 0.0)  # zero step
    with pytest.raises(ValueError):
        step_metrics([0, 1], [0, np.nan], 1.0)


def test_tracking_metrics():
    t = np.linspace(0, 2 * math.pi, 100001)
    r = np.sin(t)
    y = r - 0.01 * np.sin(3 * t)
    m = tracking_metrics(t, y, r)
    assert m.rms == pytest.approx(0.01 / math.sqrt(2), rel=1e-3)
    assert m.max == pytest.approx(0.01, rel=1e-4)
    m2 = tracking_metrics(t, y, r, t_start=3.0)
    assert m2.samples < m.samples
    with pytest.raises(ValueError):
        tracking_metrics(t, y, r[:-1])


def test_total_variation_per_second():
    t = np.arange(1001) * 1e-3  # 1 s at 1 kHz
    ramp = t.copy()  # 0 -> 1 V over 1 s
    chatter = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # +/- 1 V every tick
    tv = total_variation(t, np.column_stack([ramp, chatter, np.full(t.size, 3.0)]))
    assert tv.shape == (3,)
    assert tv[0] == pytest.approx(1.0)
    assert tv[1] == pytest.approx(2000.0)
    assert tv[2] == 0.0
    assert float(total_variation(t, ramp, t_start=0.5)) == pytest.approx(1.0)
    # a sine of amplitude A at f Hz varies by 4 A per period
    s = np.sin(2 * np.pi * 5.0 * t)
    assert float(total_variation(t, s)) == pytest.approx(20.0, rel=1e-3)


def test_total_variation_bad_input():
    with pytest.raises(ValueError):
        total_variation([0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        total_variation([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError):
        total_variation([0.0, 1.0], [1.0, math.nan])
    with pytest.raises(ValueError):
        total_variation([0.0, 1.0], [1.0, 2.0], t_start=0.5)
