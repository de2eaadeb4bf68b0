"""Designs of report 5 and 6 against DESIGN section 5 (gains to 4 significant digits)."""
import json
import math

import control as ct
import numpy as np
import pytest

from pantograph_control import joint_designs as design
from pantograph_control.joint_designs import DesignError
from pantograph_control.model import ServoModel


def sig4(x: float) -> float:
    return float(f"{x:.4g}")


def rel(a, b):
    return abs(a - b) / abs(b)


# ------------------------------------------------------------------ PV (5.2)
def test_pv_from_spec():
    d = design.design_pv(0.3, 0.2)
    assert sig4(d.zeta) == 0.8924
    assert sig4(d.wn) == 23.21
    assert round(d.kp, 3) == 15.459
    assert sig4(d.kv) == 0.5352
    # printed (rounded) values
    assert round(d.kp, 1) == 15.5 and round(d.kv, 3) == 0.535
    poles = sorted(d.poles, key=lambda z: z.imag)
    assert round(poles[1].real, 1) == -20.7 and round(poles[1].imag, 1) == 10.5
    assert poles[0] == pytest.approx(np.conj(poles[1]))
    assert d.margins.phase_margin == pytest.approx(73.2, abs=0.1)
    assert math.isinf(d.margins.gain_margin)


def test_pv_spec_reproduces_itself():
    """The designed closed loop (eq. 24) has the specified overshoot and peak time."""
    m = ServoModel()
    d = design.design_pv(0.3, 0.2, m)
    cl = ct.tf([m.gain * d.kp], [m.time_constant, 1 + m.gain * d.kv, m.gain * d.kp])
    t = np.linspace(0, 0.6, 12001)
    _, y = ct.step_response(cl, t)
    assert (y.max() - 1) * 100 == pytest.approx(0.2, abs=0.01)
    assert t[np.argmax(y)] == pytest.approx(0.3, abs=1e-3)


def test_pv_printed_gains():
    d = design.pv_from_gains(15.5, 0.535)
    assert d.margins.phase_margin == pytest.approx(73.2, abs=0.1)
    assert d.poles[0].real == pytest.approx(-20.7, abs=0.05)
    assert d.margins_filtered is not None and d.margins_filtered.phase_margin > 0


@pytest.mark.parametrize("tp, po", [(0.0, 0.2), (-0.3, 0.2), (0.3, 0.0), (0.3, -1.0), (0.3, 100.0),
                                    (float("nan"), 0.2), (0.3, "x")])
def test_pv_refuses_bad_spec(tp, po):
    with pytest.raises(DesignError) as e:
        design.design_pv(tp, po)
    assert "peak_time" in str(e.value) or "overshoot" in str(e.value)
    assert isinstance(e.value, ValueError)


def test_pv_refuses_unstable_gains():
    with pytest.raises(DesignError, match="unstable"):
        design.pv_from_gains(15.0, -2.0)  # 1 + K Kv < 0
    with pytest.raises(DesignError, match="kp"):
        design.pv_from_gains(-1.0, 0.5)


def test_p_design():
    d = design.design_p(10.0)
    assert np.all(d.poles.real < 0)
    assert d.margins.phase_margin < design.design_p(3.0).margins.phase_margin
    with pytest.raises(DesignError):
        design.design_p(0.0)


# ------------------------------------------------------------------ state feedback (6)
@pytest.mark.parametrize("method", ["acker", "place"])
def test_pole_placement_derivative(method):
    d = design.design_state_feedback_place((-13, -15, -17), method=method)
    assert [sig4(k) for k in d.kx] == [19.25, 0.6376]
    assert d.kx[0] == pytest.approx(19.2529, abs=5e-5)
    assert d.ki == pytest.approx(-95.1167, abs=5e-5)
    # report's printed values within 0.05 %
    assert rel(d.kx[0], 19.2522) < 5e-4 and rel(d.kx[1], 0.6374) < 5e-4 and rel(d.ki,
                                                                                -95.1167) < 5e-4
    np.testing.assert_allclose(np.sort(d.poles.real), [-17, -15, -13], atol=1e-6)


def test_pole_placement_luenberger():
    d = design.design_state_feedback_place((-17, -40, -60))
    assert d.kx[0] == pytest.approx(117.6405, abs=5e-5)
    assert d.kx[1] == pytest.approx(2.7035, abs=5e-5)
    assert d.ki == pytest.approx(-1170.667, abs=5e-4)
    assert rel(d.kx[0], 117.6362) < 5e-4 and rel(d.kx[1], 2.7032) < 5e-4 and rel(d.ki,
                                                                                 -1170.7) < 5e-4
    # report 6.2.1: closed-loop cutoff 14 rad/s
    assert design.closed_loop_bandwidth(d.kx, d.ki) == pytest.approx(14.0, abs=0.1)


def test_pole_placement_complex_poles():
    d = design.design_state_feedback_place((-10 + 5j, -10 - 5j, -20))
    assert np.allclose(np.sort_complex(d.poles), np.sort_complex([-10 + 5j, -10 - 5j, -20]))


@pytest.mark.parametrize("poles, msg", [((-13, -15), "expected 3"),
                                        ((-13, -15, 2), "negative real"),
                                        ((-13, -15, 0), "negative real"),
                                        ((-1 + 1j, -2, -3), "conjugate"),
                                        ((-1, -2, float("nan")), "finite"),
                                        (("a", -2, -3), "numbers")])
def test_pole_placement_refuses_bad_poles(poles, msg):
    with pytest.raises(DesignError, match=msg):
        design.design_state_feedback_place(poles)


def test_pole_placement_refuses_bad_method():
    with pytest.raises(DesignError, match="method"):
        design.design_state_feedback_place((-13, -15, -17), method="magic")


@pytest.mark.parametrize("r", [10.0, 1.0, 5.0])
def test_lq_matches_python_control(r):
    m = ServoModel()
    d = design.design_state_feedback_lq(r)
    aa, ba = m.augmented_matrices()
    k, _, e = ct.lqr(aa, ba, np.eye(3), r)
    np.testing.assert_allclose(d.gain, np.ravel(k), rtol=1e-8)
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(e), rtol=1e-6)
    assert d.method == "lq" and d.r == r and d.alpha == 0.0


def test_lq_bandwidth_and_alpha():
    d = design.design_state_feedback_lq(1.0, bandwidth=10.0)
    assert design.closed_loop_bandwidth(d.kx, d.ki) == pytest.approx(10.0, rel=1e-6)
    assert np.all(d.poles.real < -d.alpha)
    d2 = design.design_state_feedback_lq(1.0, alpha=d.alpha)
    np.testing.assert_allclose(d2.gain, d.gain, rtol=1e-9)
    with pytest.raises(DesignError, match="alpha or bandwidth"):
        design.design_state_feedback_lq(1.0, alpha=3.0, bandwidth=10.0)
    with pytest.raises(DesignError):
        design.design_state_feedback_lq(1.0, bandwidth=-1.0)
    with pytest.raises(DesignError):
        design.design_state_feedback_lq(-1.0)
    with pytest.raises(DesignError, match="Q"):
        design.design_state_feedback_lq(1.0, q=[[1, 2, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(DesignError, match="Q"):
        design.design_state_feedback_lq(1.0, q=-np.eye(3))


def test_state_feedback_from_gains_refuses_unstable():
    with pytest.raises(DesignError, match="unstable"):
        design.state_feedback_from_gains([19.25, 0.6376], +95.0)
    with pytest.raises(DesignError, match="finite"):
        design.state_feedback_from_gains([float("inf"), 0.6], -95.0)


# ------------------------------------------------------------------ observers (6.2, 6.3)
def test_luenberger_pole_placement():
    d = design.design_luenberger_place((-400, -100))
    assert sig4(d.gain[0]) == 477.2 and d.gain[0] == pytest.approx(477.22, abs=0.005)
    assert d.gain[1] == pytest.approx(29129.4, abs=0.05)
    assert rel(d.gain[0], 477.21) < 5e-4 and rel(d.gain[1], 29127.0) < 5e-4
    np.testing.assert_allclose(np.sort(d.poles.real), [-400, -100], rtol=1e-9)
    d2 = design.design_luenberger_place((-400, -100), method="place")
    np.testing.assert_allclose(d2.gain, d.gain, rtol=1e-8)
    with pytest.raises(DesignError):
        design.design_luenberger_place((-400,))
    with pytest.raises(DesignError):
        design.design_luenberger_place((-400, 10))


def test_luenberger_lq_duality():
    d = design.design_luenberger_lq(50.0, 1.0)
    m = ServoModel()
    a, _, c, _ = m.matrices()
    k, _, _ = ct.lqr(a.T, c.T, 50 * np.eye(2), 1.0)
    np.testing.assert_allclose(d.gain, np.ravel(k), rtol=1e-8)
    assert np.all(d.poles.real < 0)


def test_kalman_gain():
    d = design.design_kalman(50.0, 0.1)
    m = ServoModel()
    a, _, c, _ = m.matrices()
    lg, _, _ = ct.lqe(a, np.eye(2), c, 50 * np.eye(2), 0.1)
    np.testing.assert_allclose(d.gain, np.ravel(lg), rtol=1e-8)
    assert d.gain[0] == pytest.approx(22.37, abs=0.01)
    with pytest.raises(DesignError, match="R"):
        design.design_kalman(50.0, 0.0)
    with pytest.raises(DesignError, match="Q"):
        design.design_kalman([[1, 0, 0]], 0.1)


def test_observer_from_gain_refuses_unstable():
    with pytest.raises(DesignError, match="unstable"):
        design.observer_from_gain([-100.0, 0.0])


def test_design_with_other_model_changes_gains():
    a = design.design_state_feedback_place((-13, -15, -17), ServoModel(gain=1.6))
    b = design.design_state_feedback_place((-13, -15, -17))
    assert a.kx[0] < b.kx[0]


def test_as_dict_is_json():
    for d in (design.design_pv(), design.design_p(3.0), design.design_state_feedback_lq(5.0),
              design.design_kalman()):
        json.dumps(d.as_dict(), allow_nan=True)


def test_lq_bandwidth_alpha_is_kept_between_processes_exactly(tmp_path, monkeypatch):
    """The bandwidth search's alpha is stored and gives the same design to the last bit.

    Stored for the start-up (issue 15); a damaged entry is not used.
    """
    import json

    from pantograph_control import state_feedback_design as dz

    path = tmp_path / "alpha.json"
    monkeypatch.setenv("PANTOGRAPH_DESIGN_CACHE", str(path))
    m = ServoModel()
    dz._ALPHA_CACHE.clear()
    first = dz.design_state_feedback_lq(5.0, None, m, bandwidth=13.0)
    stored = json.loads(path.read_text())
    assert len(stored) == 1 and float.fromhex(next(iter(stored.values()))) == first.alpha
    dz._ALPHA_CACHE.clear()  # a new process: from the file
    calls = []
    monkeypatch.setattr(dz, "_lq_for_bandwidth_search", lambda *a: calls.append(a) or first)
    again = dz.design_state_feedback_lq(5.0, None, m, bandwidth=13.0)
    assert not calls
    assert (np.array_equal(again.kx, first.kx) and again.ki == first.ki
            and again.alpha == first.alpha)
    # a damaged value (another alpha) is refused: the search runs
    key = next(iter(stored))
    path.write_text(json.dumps({key: (first.alpha * 1.5).hex()}))
    dz._ALPHA_CACHE.clear()
    dz.design_state_feedback_lq(5.0, None, m, bandwidth=13.0)
    assert len(calls) == 1
    # PANTOGRAPH_DESIGN_CACHE=0: no file
    monkeypatch.setenv("PANTOGRAPH_DESIGN_CACHE", "0")
    assert dz.alpha_cache_file() is None
    dz._ALPHA_CACHE.clear()
