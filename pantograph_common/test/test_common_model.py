"""pantograph_common.model against independent references.

SciPy's cont2discrete, python-control.
"""
import math

import control as ct
import numpy as np
import pytest
import scipy.signal

from pantograph_common import report
from pantograph_common.model import (IDENTIFIED, JointModel, PlantModel, delayed_zoh, split_delay,
                                     zoh)


def test_defaults_are_the_report_constants():
    m = JointModel()
    assert (m.gain, m.time_constant, m.delay) == report.FINAL_MODEL
    assert (m.dead_zone, m.voltage_limit) == (report.DEAD_ZONE_V, report.VOLTAGE_LIMIT_V)
    assert IDENTIFIED == m and hash(IDENTIFIED) == hash(JointModel())
    assert PlantModel().encoder_resolution == pytest.approx(math.radians(360 / 4096))


@pytest.mark.parametrize("kw,word",
                         [(dict(gain=0.0), "gain"), (dict(time_constant=-1.0), "time_constant"),
                                     (dict(delay=-1e-3), "delay"), (dict(gain="1.5"), "gain"),
                                     (dict(delay=True), "delay"),
                                     (dict(coulomb_voltage=1.0), "coulomb")])
def test_bad_joint_is_refused_by_name(kw, word):
    with pytest.raises(ValueError, match=word):
        JointModel(**kw)


def test_bad_plant_is_refused():
    with pytest.raises(ValueError, match="joints"):
        PlantModel(joints=(JointModel(),))
    with pytest.raises(ValueError, match="encoder_counts"):
        PlantModel(encoder_counts=0)


@pytest.mark.parametrize("h", [1e-4, 1e-3, 0.005, 0.3])
def test_zoh_equals_scipy_cont2discrete(h):
    a, b = JointModel(1.2, 0.05).continuous()
    ref = scipy.signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), h, method="zoh")
    phi, gam = zoh(a, b, h)
    np.testing.assert_allclose(phi, ref[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gam, ref[1], rtol=1e-12, atol=1e-18)
    with pytest.raises(ValueError, match="ts"):
        zoh(a, b, 0.0)


def test_split_delay_snaps_round_off_and_keeps_fractions():
    assert split_delay(0.011, 0.001) == (11, 0.0)
    assert split_delay(0.015, 0.005) == (3, 0.0)
    assert split_delay(0.0, 0.001) == (0, 0.0)
    n, f = split_delay(0.0123, 0.002)
    assert n == 6 and f == pytest.approx(0.15)


@pytest.mark.parametrize("delay", [0.0, 0.004, 0.0123])
def test_delay_states_equal_python_control_with_the_delay_line(delay):
    """The delay-state system's impulse response is the delayed ZOH model's, computed apart.

    Python-control's c2d of the undelayed plant driven by the delayed, split input.
    """
    ts = 0.002
    m = JointModel(delay=delay)
    dm = m.delayed(ts, delay)
    ds = dm.delay_states(min_buffer=1)
    assert ds.n_buffer >= 1 and ds.delay_samples == dm.n_delay
    n_steps = 20
    z = np.zeros(ds.nz)
    u = np.zeros(n_steps)
    u[0] = 1.0
    ys = []
    for k in range(n_steps):
        z = ds.a @ z + ds.b[:, 0] * u[k]
        ys.append(z[0])
    # reference: fine ZOH grid (ts / 20) of the plant under u(t - delay), python-control's c2d
    sub = 20
    h = ts / sub
    sysd = ct.c2d(m.state_space(), h, "zoh")
    x = np.zeros(2)
    ref = []
    for k in range(n_steps):
        for s in range(sub):
            t = k * ts + s * h + h / 2
            i = math.floor((t - delay) / ts)
            uu = u[i] if 0 <= i < n_steps else 0.0
            x = sysd.A @ x + sysd.B[:, 0] * uu
        ref.append(x[0])
    np.testing.assert_allclose(ys, ref, rtol=1e-9, atol=1e-13)


def test_delayed_zoh_rejects_bad_input():
    a, b = JointModel().continuous()
    with pytest.raises(ValueError, match="delay"):
        delayed_zoh(a, b, 0.001, -0.1)
    with pytest.raises(ValueError, match="ts"):
        delayed_zoh(a, b, float("nan"), 0.01)
