"""Identification (report 4.2 and 4.4.2) on data simulated with the plant of pantograph_sim."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from pantograph_control.identify import (find_experiments, fit_square_wave, frequency_point,
                                         frequency_point_detail, identify_square_wave, main,
                                         model_phase, model_response, sine, sine_amplitude,
                                         square_wave, window_derivative)
from pantograph_sim.plant import MotorParameters, PantographPlant, PlantConfig, simulate_open_loop

RATE = 1000.0
DT = 1.0 / RATE


def run_open_loop(config: PlantConfig, volts_a: np.ndarray, volts_b: np.ndarray | None = None,
                  lead: int = 100) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (t, voltages (N, 2), encoder angles (N, 2)) of an open-loop run from rest.

    ``lead`` samples of 0 V first; row k: the angle measured at t_k and the voltage held from t_k.
    """
    vb = np.zeros_like(volts_a) if volts_b is None else volts_b
    u = np.zeros((lead + volts_a.size, 2))
    u[lead:, 0] = volts_a
    u[lead:, 1] = vb
    plant = PantographPlant(config, DT)
    _, meas = simulate_open_loop(plant, u)
    return np.arange(u.shape[0]) * DT, u, meas[:-1]


# ----------------------------------------------------------------------------- generators
def test_square_wave_levels_and_period():
    t, v = square_wave(1.0, 0.4, 2.0, RATE, centered=False)
    assert t.size == 2000 and t[1] - t[0] == pytest.approx(DT)
    assert set(np.unique(v)) == {-1.0, 1.0}
    edges = np.flatnonzero(np.diff(v) != 0) + 1
    assert np.allclose(np.diff(edges), 200)  # half period = 0.2 s = 200 samples
    assert v[0] == 1.0 and edges[0] == 200
    # centered: the first level lasts a quarter period, so the arm swings about its start
    _, vc = square_wave(1.0, 0.4, 2.0, RATE)
    assert np.flatnonzero(np.diff(vc) != 0)[0] + 1 == 100
    _, vo = square_wave(0.5, 0.4, 1.0, RATE, offset=0.2)
    assert set(np.round(np.unique(vo), 12)) == {-0.3, 0.7}


def test_sine_profile():
    t, v = sine(2.0, 5.0, 1.0, RATE, phase=0.3)
    assert np.allclose(v, 2.0 * np.sin(5.0 * t + 0.3))
    assert sine_amplitude(10.0, 0.1) == pytest.approx(
        0.1 * 10.0 * math.hypot(1, 10.0 * 0.0439) / 1.53)
    assert sine_amplitude(0.1, 0.1) == 0.5  # clamped above the dead zone
    assert sine_amplitude(200.0, 1.0) == 10.0  # clamped to the amplifier


@pytest.mark.parametrize("bad", [dict(amplitude=0), dict(period=-1), dict(duration=float("nan")),
                                 dict(rate=0), dict(period=0.001)])
def test_square_wave_rejects_bad_input(bad):
    kwargs = dict(amplitude=1.0, period=0.4, duration=1.0, rate=RATE) | bad
    with pytest.raises(ValueError):
        square_wave(**kwargs)


def test_sine_rejects_frequency_above_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        sine(1.0, 4000.0, 1.0, RATE)


def test_window_derivative_is_the_ten_sample_difference():
    t = np.arange(50) * DT
    y = 3.0 * t ** 2
    w = window_derivative(t, y)
    assert np.all(np.isnan(w[:10]))
    assert np.allclose(w[10:], 3.0 * (t[10:] + t[:-10]))  # exact for a parabola


# ----------------------------------------------------------------------------- square waves
@pytest.mark.parametrize("motor", [0, 1])
@pytest.mark.parametrize("amplitude", [0.6, 1.0, 1.5])
def test_square_wave_recovers_the_simulator_model(motor, amplitude):
    """Report 4.2 on the default (bench-like) simulator.

    Dead zone, Stribeck friction, encoder quantisation and configuration-dependent tau all on. K
    within 3 %, tau 5 %, d one sample.
    """
    config = PlantConfig()
    truth = config.motor_a if motor == 0 else config.motor_b
    _, v = square_wave(amplitude, 0.4, 2.4, RATE)
    t, u, y = run_open_loop(config, v if motor == 0 else np.zeros_like(v),
                            None if motor == 0 else v)
    k, tau, d = identify_square_wave(t, u[:, motor], y[:, motor])
    assert k == pytest.approx(truth.gain, rel=0.03)
    assert tau == pytest.approx(truth.time_constant, rel=0.05)
    assert abs(d - truth.delay) <= DT


def test_square_wave_recovers_other_parameters_and_a_fractional_delay():
    """Not tuned to the default values: K 1.2, tau 0.06 s, d 12.5 ms (not a whole sample)."""
    config = PlantConfig().with_motors(gain=1.2, time_constant=0.06, delay=0.0125)
    _, v = square_wave(1.0, 0.5, 3.0, RATE)
    t, u, y = run_open_loop(config, v)
    fit = fit_square_wave(t, u[:, 0], y[:, 0])
    assert fit.gain == pytest.approx(1.2, rel=0.03)
    assert fit.time_constant == pytest.approx(0.06, rel=0.05)
    assert abs(fit.delay - 0.0125) <= DT
    assert fit.edges >= 10
    # the residual is about the encoder quantisation seen through the 10-sample derivative
    count = 2 * math.pi / 4096
    assert fit.rms_residual < count / (10 * DT)
    # the report's graphical estimates are the starting point: right order of magnitude
    assert 0.8 < fit.classical[0] / 1.2 < 1.2


def test_square_wave_is_exact_on_the_linear_model():
    motor = replace(MotorParameters(), dead_zone=0.0)
    config = PlantConfig(motor_a=motor, motor_b=motor, quantise=False,
                         configuration_dependent_tau=False)
    _, v = square_wave(1.0, 0.4, 2.0, RATE)
    t, u, y = run_open_loop(config, v)
    fit = fit_square_wave(t, u[:, 0], y[:, 0])
    assert fit.gain == pytest.approx(1.53, rel=1e-5)
    assert fit.time_constant == pytest.approx(0.0439, rel=1e-4)
    assert fit.delay == pytest.approx(0.01, abs=1e-6)
    assert fit.rms_residual < 1e-6


def test_square_wave_rejects_bad_records():
    t = np.arange(200) * DT
    with pytest.raises(ValueError, match="never changes"):
        fit_square_wave(t, np.zeros(200), np.zeros(200))
    with pytest.raises(ValueError, match="same length"):
        fit_square_wave(t, np.ones(199), np.zeros(200))
    with pytest.raises(ValueError, match="finite"):
        fit_square_wave(t, np.ones(200), np.full(200, np.nan))
    with pytest.raises(ValueError, match="increasing"):
        fit_square_wave(t[::-1], np.ones(200), np.zeros(200))


# ----------------------------------------------------------------------------- sines
LINEAR_WITH_DELAY = PlantConfig(motor_a=replace(MotorParameters(), dead_zone=0.0),
                                motor_b=replace(MotorParameters(), dead_zone=0.0),
                                quantise=False, configuration_dependent_tau=False)


def sine_run(config: PlantConfig, omega: float, angle_amplitude: float = 0.1,
             min_voltage: float = 0.5):
    amp = sine_amplitude(omega, angle_amplitude, min_voltage=min_voltage)
    _, v = sine(amp, omega, max(2.0, 0.3 + 3 * 2 * math.pi / omega), RATE)
    return run_open_loop(config, v, lead=0)


@pytest.mark.parametrize("omega", [1.5, 6.0, 22.78, 50.0])
def test_frequency_points_match_the_model(omega):
    """On the linear plant with its 10 ms delay the points fall on G(jw).

    Within gain 0.1 %, phase 0.1 deg, across the crossover (1.53 rad/s) and the pole (22.78 rad/s).
    """
    t, u, y = sine_run(LINEAR_WITH_DELAY, omega)
    gain, phase = frequency_point(t, u[:, 0], y[:, 0], omega)
    g = model_response(omega, 1.53, 0.0439, 0.01)
    assert gain == pytest.approx(abs(g), rel=1e-3)
    assert math.degrees(phase) == pytest.approx(math.degrees(model_phase(omega)), abs=0.1)
    assert -2 * math.pi < phase <= 0


@pytest.mark.parametrize("omega", [12.0, 25.0])
def test_frequency_points_on_the_bench_like_simulator(omega):
    """With dead zone, friction and quantisation the points stay within 3 % and 2 deg of the model.

    Away from the lowest frequencies (where the dead zone distorts the response, report 4.4.2).
    """
    t, u, y = sine_run(PlantConfig(), omega)
    gain, phase = frequency_point(t, u[:, 0], y[:, 0], omega)
    assert gain == pytest.approx(abs(model_response(omega)), rel=0.03)
    assert math.degrees(phase) == pytest.approx(math.degrees(model_phase(omega)), abs=2.0)


def test_detrending_removes_a_drift_without_biasing_the_point():
    """A linear drift of the angle (asymmetric dead zone, report Fig. 15) is removed.

    With only two periods a plain linear detrend would bias the gain by up to 0.61/M^2 = 15 %.
    """
    from scipy.signal import detrend

    omega = 3.0
    t = np.arange(0, 3 * 2 * math.pi / omega + 0.3, DT)
    u = np.sin(omega * t)
    y = 0.2 * np.sin(omega * t - 2.8) + 0.05 * t + 0.3
    p = frequency_point_detail(t, u, y, omega, zoh=False)
    assert p.periods == 2  # cut from the first to the last upward zero crossing after settling
    assert p.t_start == pytest.approx(2 * math.pi / omega, abs=DT)
    assert p.gain == pytest.approx(0.2, rel=2e-3)
    assert p.phase == pytest.approx(-2.8, abs=1e-3)
    # what a plain linear detrend of the same window would give
    sel = (t >= p.t_start - 1e-12) & (t < p.t_end - 1e-12)
    naive = np.fft.rfft(detrend(y[sel]))[2] / np.fft.rfft(u[sel] - u[sel].mean())[2]
    assert abs(abs(naive) / 0.2 - 1) > 0.1


def test_frequency_point_needs_whole_periods():
    t = np.arange(0, 1.0, DT)
    with pytest.raises(ValueError, match="period"):
        frequency_point(t, np.sin(2.0 * t), np.sin(2.0 * t), 2.0)
    with pytest.raises(ValueError, match="omega"):
        frequency_point(t, np.sin(2.0 * t), np.sin(2.0 * t), -1.0)


# ----------------------------------------------------------------------------- records and bags
def composite_record():
    """Square wave on servo_a, then a sine on servo_b, then a closed-loop-like command."""
    _, sq = square_wave(1.0, 0.4, 2.4, RATE)
    _, sn = sine(1.0, 12.0, 2.0, RATE)
    rest = np.zeros(500)
    rng = np.random.default_rng(1)
    noisy = np.convolve(rng.normal(0, 2, 1500), np.ones(20) / 20, mode="same")
    va = np.concatenate([sq, rest, np.zeros_like(sn), rest, noisy])
    vb = np.concatenate([np.zeros_like(sq), rest, sn, rest, np.zeros_like(noisy)])
    return run_open_loop(PlantConfig(), va, vb)


def test_find_experiments_classifies_square_waves_and_sines():
    t, u, _ = composite_record()
    found = find_experiments(t, u)
    assert [(e.kind, e.motor) for e in found] == [("square", 0), ("sine", 1)]
    assert found[0].amplitude == pytest.approx(1.0)
    assert found[0].period == pytest.approx(0.4, abs=2 * DT)
    assert found[1].omega == pytest.approx(12.0, rel=1e-4)


def test_identify_command_on_a_bag(tmp_path, capsys):
    t, u, y = composite_record()
    bag = tmp_path / "ident"
    write_joint_states(bag, t, u, y)
    out = tmp_path / "out"
    js = tmp_path / "ident.json"
    assert main([str(bag), "--out", str(out), "--json", str(js), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "servo_a" in text and "frequency points" in text
    result = json.loads(js.read_text())
    model = result["models"]["servo_a"]
    assert model["K"] == pytest.approx(1.53, rel=0.03)
    assert model["tau"] == pytest.approx(0.0439, rel=0.05)
    assert abs(model["d"] - 0.01) <= DT
    (point,) = result["sine"]
    assert point["motor"] == "servo_b" and point["omega"] == pytest.approx(12.0, rel=1e-4)
    assert point["gain"] == pytest.approx(abs(model_response(12.0)), rel=0.05)
    assert (out / "bode_servo_b.png").stat().st_size > 10000


def test_square_wave_with_dropped_commands_is_still_found_and_identified():
    """Ticks at 0 V in the middle of the wave (a late command, the driver's watchdog).

    The wave is still recognised, and the fit uses the voltage as applied.
    """
    _, v = square_wave(1.0, 0.4, 2.4, RATE)
    rng = np.random.default_rng(7)
    v[rng.choice(np.arange(150, v.size), size=v.size // 20, replace=False)] = 0.0
    t, u, y = run_open_loop(PlantConfig(), v)
    (exp,) = find_experiments(t, u)
    assert exp.kind == "square" and exp.motor == 0
    k, tau, d = identify_square_wave(t[exp.start - 100:exp.stop], u[exp.start - 100:exp.stop, 0],
                                     y[exp.start - 100:exp.stop, 0])
    assert k == pytest.approx(1.53, rel=0.03)
    assert tau == pytest.approx(0.0439, rel=0.05)
    assert abs(d - 0.01) <= DT


def write_joint_states(path, t, u, y, stamps=None):
    from pantograph_control.bag import BagWriter, make_typestore

    store = make_typestore()
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    stamps = t if stamps is None else stamps
    with BagWriter(path, typestore=store) as writer:
        writer.add_topic("/pantograph/joint_states", "sensor_msgs/msg/JointState")
        for k in range(t.size):
            ns = int(round(stamps[k] * 1e9))
            msg = JointState(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                           frame_id=""),
                             name=["servo_a", "servo_b"], position=y[k].copy(),
                             velocity=np.zeros(2), effort=u[k].copy())
            writer.write("/pantograph/joint_states", ns, msg)


def test_ticks_time_base_for_the_real_time_simulator(tmp_path):
    """The real-time simulator's K is right on the ticks time base, 8 % low from the stamps.

    The simulator advances its plant one period per tick, but stamps its ticks with the wall
    clock, which runs ahead when ticks are late (here 8 % on average): identified from the
    stamps, K comes out 8 % low; on the ticks time base it is right.
    """
    from pantograph_control.identify import identify_bag

    _, v = square_wave(1.0, 0.4, 2.4, RATE)
    t, u, y = run_open_loop(PlantConfig(), v)
    late = np.where(np.arange(t.size) % 25 == 0, 3.0, 1.0)  # every 25th tick 2 ms late
    stamps = np.concatenate([[0.0], np.cumsum(late[1:] * DT)])
    bag = tmp_path / "rt"
    write_joint_states(bag, t, u, y, stamps)
    ticks = identify_bag(bag, time_base="ticks")["models"]["servo_a"]
    assert ticks["K"] == pytest.approx(1.53, rel=0.03)
    assert ticks["tau"] == pytest.approx(0.0439, rel=0.05)
    wall = identify_bag(bag)["models"]["servo_a"]
    assert wall["K"] < 0.95 * 1.53
    with pytest.raises(ValueError, match="time_base"):
        identify_bag(bag, time_base="wall")


def test_identify_command_fails_clearly_without_experiments(tmp_path, capsys):
    assert main([str(tmp_path / "missing"), "--no-progress"]) == 1
    assert "does not exist" in capsys.readouterr().err
