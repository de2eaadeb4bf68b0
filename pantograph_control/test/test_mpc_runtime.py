"""Tests of the MPC as the node's controller (pantograph_control.mpc_runtime; report 7).

Preview timing, friction compensation, LQ fallback. Closed loops use the node's timing: the
command answering tick k acts from tick k+1, the reference and preview are stamped one tick before
the estimate they are used with (measured in the lockstep stack).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from pantograph_common.loop import run_loop
from pantograph_control.joint_designs import DesignError
from pantograph_control.model import ServoModel
from pantograph_control.mpc import MpcController
from pantograph_control.mpc_runtime import FrictionCompensation, MpcRuntime

RATE = 1000.0
DT = 1.0 / RATE
PREVIEW = 0.005 * np.arange(1, 21)  # reference/preview points [s from its stamp] (ik node)
CENTER = (0.1, -0.1)  # rad
# the 2 cm circle's joint motion: +-7.5 deg, 1.25 rad/s (0.16 rad/s peak)
AMPLITUDE, OMEGA = 0.13, 1.25


def runtime(**params) -> MpcRuntime:
    """Return the node's MPC (1 kHz driver, 200 Hz MPC) without wall-clock fallbacks."""
    rt = MpcRuntime([ServoModel(), ServoModel()], RATE, 200.0, 10.0, params)
    rt.config = replace(rt.config, time_budget_s=10.0)
    rt.mpc = MpcController(rt.config)
    return rt


def circle_joints(t):
    """Joint references of a circle-like motion (each joint reverses once per half period)."""
    t = np.asarray(t, dtype=float)
    return np.stack(
        [CENTER[0] + AMPLITUDE * np.cos(OMEGA * t), CENTER[1] + AMPLITUDE * np.sin(OMEGA * t)], -1
    )


def closed_loop(rt: MpcRuntime, plant_config, t0=1.5, seconds=3.0, preview=True):
    """Run ``rt`` on a pantograph_sim plant at 1 kHz along circle_joints from t0.

    Return (t, true angles, references at t) with the plant starting at rest on the reference.
    """
    from pantograph_sim.plant import PantographPlant

    plant = PantographPlant(plant_config, dt=DT)
    plant.reset(tuple(circle_joints(t0)))
    rt.reset(plant.measure())
    ts, true, ref = [], [], []

    def law(k, y, written):  # written: the command answering the previous tick, acting from now on
        t = t0 + k * DT
        t_ref = t - DT  # reference and preview of the previous tick
        if preview and k % rt.decimation == 0:
            rt.set_preview(PREVIEW, circle_joints(t_ref + PREVIEW))
        cmd = np.array(rt.compute(circle_joints(t_ref), (0.0, 0.0), (0.0, 0.0), y, (0.0, 0.0)))
        assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd) <= 10.0)
        ts.append(t)
        true.append(plant.position)
        ref.append(circle_joints(t))
        return cmd

    run_loop(plant, law, int(round(seconds / DT)))
    return np.array(ts), np.array(true), np.array(ref)


def linear_plant():
    from pantograph_sim.plant import MotorParameters, PlantConfig

    motor = MotorParameters(dead_zone=0.0)  # 4.3 model with the 10 ms delay, no friction
    return PlantConfig(
        motor_a=motor, motor_b=motor, quantise=False, configuration_dependent_tau=False
    )


# --------------------------------------------------------------------------- friction curve
def test_friction_curve_is_the_stribeck_dead_zone_and_odd():
    f = FrictionCompensation()  # 0.25 V at rest -> 0 V at 0.1 rad/s, sign smoothed over 0.02 rad/s
    w = np.array([0.0, 0.01, 0.02, 0.05, 0.1, 0.5])
    expected = np.array([0.0, 0.5 * 0.225, 0.2, 0.125, 0.0, 0.0])
    np.testing.assert_allclose(f.voltage(w), expected, atol=1e-12)
    np.testing.assert_allclose(f.voltage(-w), -expected, atol=1e-12)
    coulomb = FrictionCompensation(coulomb_v=0.05)
    assert coulomb.voltage(1.0) == pytest.approx(0.05) and coulomb.voltage(-1.0) == pytest.approx(
        -0.05
    )
    assert not FrictionCompensation(static_v=0.0).enabled


@pytest.mark.parametrize("kwargs, word", [
    (dict(static_v=-0.1), "static_v"),
    (dict(coulomb_v=0.3), "coulomb_v"),
    (dict(smoothing_velocity=0.0), "smoothing_velocity"),
    (dict(stribeck_velocity=float("nan")), "stribeck_velocity"),
    (dict(static_v="high"), "static_v"),
])
def test_bad_friction_compensation_is_refused(kwargs, word):
    with pytest.raises(ValueError, match=word):
        FrictionCompensation(**kwargs)


@pytest.mark.parametrize("params, word", [
    ({"friction_static": -1.0}, "static_v"),
    ({"friction_coulomb": 0.5}, "coulomb_v"),
    ({"preview_delay": -0.001}, "preview_delay"),
    ({"friction_speed": 0.1}, "friction_speed"),
])
def test_bad_runtime_parameters_are_refused_by_name(params, word):
    with pytest.raises(DesignError, match=word):
        MpcRuntime([ServoModel(), ServoModel()], RATE, 200.0, 10.0, params)


# --------------------------------------------------------------------------- preview timing
def test_preview_is_read_at_its_age():
    rt = runtime()
    slope = np.array([0.2, -0.1])  # rad/s: a ramp is interpolated exactly
    rt.set_preview(PREVIEW, PREVIEW[:, None] * slope)
    assert rt.preview_age() == pytest.approx(DT)  # default: one driver period old on arrival
    rows = rt._reference_rows(np.zeros(2))
    # the MPC plans from the state predicted at t_k + c + d (one tick until the command is applied,
    # the 10 ms plant delay): row i is the reference at that instant + (i + 1) Ts
    lead = DT + 0.01
    np.testing.assert_allclose(
        rows, (DT + lead + rt.config.Ts * np.arange(1, 21))[:, None] * slope, atol=1e-12
    )
    for _ in range(3):
        rt.compute((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert rt.preview_age() == pytest.approx(4 * DT)  # ages a driver period per tick
    rt.set_preview(PREVIEW, PREVIEW[:, None] * slope, stamp=10.0)
    assert rt.preview_age(stamp=10.0025) == pytest.approx(0.0025)  # both stamps: their difference
    # stale beyond its horizon: the constant reference
    np.testing.assert_array_equal(rt._reference_rows(np.array([0.3, 0.4]), stamp=10.5), [0.3, 0.4])
    with pytest.raises(ValueError, match="stamp"):
        rt.set_preview(PREVIEW, PREVIEW[:, None] * slope, stamp=float("inf"))


def test_aligned_preview_removes_the_tracking_lag_on_the_linear_plant():
    """The reference of the previous tick read as if fresh lags by one driver period.

    Report 7.2.2's circle: 0.024 mm RMS; read at its age, the linear plant follows to within
    microradians.
    """
    errors = {}
    for delay in (0.0, DT):
        t, true, ref = closed_loop(
            runtime(preview_delay=delay, friction_static=0.0), linear_plant(), seconds=1.5
        )
        late = t >= t[0] + 0.5
        errors[delay] = float(np.sqrt(np.mean((true[late] - ref[late]) ** 2)))
    lag = AMPLITUDE * OMEGA * DT / math.sqrt(2.0)  # RMS of a 1 ms lag along the sinusoids
    assert errors[0.0] == pytest.approx(lag, rel=0.3)
    assert errors[DT] < 0.05 * errors[0.0]


# --------------------------------------------------------------------------- friction compensation
def test_friction_compensation_removes_the_stick_slip_at_velocity_reversals():
    """Friction compensation at the predicted velocity cuts the error at the reversals.

    pantograph_sim plant (dead zone / Stribeck friction, 10 ms delay, 4096-count encoder, tau
    varying with the pose): each joint reverses twice in the window; compensating the friction at
    the predicted velocity cuts the error (stick-slip of 0.1-0.2 deg without; measured RMS 0.055
    -> 0.034 deg, max 0.22 -> 0.16 deg).
    """
    from pantograph_sim.plant import PlantConfig

    stats = {}
    for static in (0.0, 0.25):
        # the stiff weights this was measured with (r_rate 0.05, q 3e4 / 3): the default r_rate
        # 1 smooths the stick-slip itself, which leaves less for the compensation to remove
        rt = runtime(friction_static=static)
        rt.config = replace(
            rt.config, r_rate=(0.05, 0.05), q_position=(3e4, 3e4), q_velocity=(3.0, 3.0)
        )
        rt.mpc = MpcController(rt.config)
        t, true, ref = closed_loop(rt, PlantConfig(), seconds=5.2)
        late = t >= t[0] + 0.5
        err = np.abs(true[late] - ref[late])
        stats[static] = (float(np.sqrt(np.mean(err ** 2))), float(err.max()))
    (rms_off, max_off), (rms_on, max_on) = stats[0.0], stats[0.25]
    assert rms_on < 0.8 * rms_off
    assert max_on < 0.8 * max_off
    assert rms_on < math.radians(0.04)


def test_models_see_the_command_without_the_friction_compensation():
    rt = runtime()
    rt.reset((0.0, 0.0))
    # a slow ramp: the predicted speed stays in the Stribeck band, so the compensation is active
    slope = np.array([0.03, -0.03])
    solves = []
    for k in range(11):
        if k % 5 == 0:
            rt.set_preview(PREVIEW, (k * DT + PREVIEW)[:, None] * slope)
        u = rt.compute(k * DT * slope, slope, (0.0, 0.0), k * DT * slope, slope)
        if k % 5 == 0:
            solves.append((u.copy(), rt.friction_voltage.copy(), rt.mpc.delay_line[0].copy()))
    (_, _, _), (sent, friction, _), (_, _, line_after) = solves
    assert np.all(np.abs(friction) > 0.05) and np.all(np.sign(friction) == np.sign(slope))
    # the next solve shifted the linear part (sent - friction) into the MPC's delay line
    np.testing.assert_allclose(line_after, sent - friction, atol=1e-12)


# --------------------------------------------------------------------------- fallback
def test_fallback_is_the_lq_law_along_the_preview():
    """Every solve over budget: each tick is answered by the delay-aware LQ law.

    With the preview's feed-forward it still follows the circle (the constant-reference LQ lags
    it).
    """
    rt = runtime(friction_static=0.0)
    rt.config = replace(rt.config, time_budget_s=1e-9)
    rt.mpc = MpcController(rt.config)
    t, true, ref = closed_loop(rt, linear_plant(), seconds=1.5)
    assert rt.fallback and rt.fallbacks == rt.solves > 0
    late = t >= t[0] + 0.5
    rms = float(np.sqrt(np.mean((true[late] - ref[late]) ** 2)))
    assert rms < 0.2 * AMPLITUDE * OMEGA * 0.005  # well below one MPC period of lag


def test_lq_tracking_command_matches_the_unconstrained_mpc_on_a_steady_ramp():
    from pantograph_common.model import JointModel
    from pantograph_control.mpc import MpcConfig

    cfg = MpcConfig(time_budget_s=10.0, position_lower=(None, None), position_upper=(None, None))
    mpc = MpcController(cfg)
    model = (
        JointModel(1.53, 0.0439, 0.0)
        .delayed(cfg.Ts, cfg.computation_delay_s + 0.01)
        .delay_states(min_buffer=1)
    )
    z = np.zeros((2, model.nz))
    u_prev = np.zeros(2)
    w = np.array([0.1, -0.05])
    for k in range(200):
        t = k * cfg.Ts
        ramp = (t + cfg.Ts * np.arange(1, 21))[:, None] * w
        x0 = z[:, :2].copy()
        res = mpc.solve(x0, u_prev, ramp)
        lq = mpc.lq_tracking_command(x0, ramp)
        for j in range(2):
            z[j] = model.a @ z[j] + model.b[:, 0] * res.u[j]
        u_prev = res.u
    np.testing.assert_allclose(lq, res.u, atol=1e-6)
    np.testing.assert_allclose(res.u, w / 1.53, atol=1e-6)  # the velocity feed-forward, no lag
    assert not np.allclose(mpc.lq_command(x0, ramp[0]), res.u, atol=1e-3)


# --------------------------------------------------------------------------- main job metric
def test_corner_error_takes_the_largest_error_near_a_corner():
    from pantograph_control.experiments import corner_error

    square = np.array([[0.0, 0.0], [0.025, 0.0], [0.025, 0.025], [0.0, 0.025]])
    reference = np.array([[0.0125, 0.0], [0.024, 0.001], [0.025, 0.0125], [0.001, 0.0245]])
    error = np.array([5.0, 0.3, 7.0, 0.4]) * 1e-3
    assert corner_error(reference, error, square) == pytest.approx(0.4e-3)
    assert math.isnan(corner_error(reference[[0, 2]], error[[0, 2]], square))


# --------------------------------------------------------------------------- late commands
def late_step(latency: int, feed_applied: bool, seconds: float = 0.6):
    """Run a 23.65 deg step of joint A on the pantograph_sim plant with late commands.

    The command answering tick k is applied only at tick k + 1 + ``latency``; the MPC is told the
    voltage applied at each tick (joint_states ``effort``) or not. Return the step metrics of
    joint A (true angle).
    """
    from pantograph_control.metrics import step_metrics
    from pantograph_sim.plant import PantographPlant, PlantConfig

    target = np.array([math.radians(23.65), 0.0])
    rt = runtime()
    plant = PantographPlant(PlantConfig(), dt=DT)
    plant.reset((0.0, 0.0))
    rt.reset(plant.measure())
    in_flight = [np.zeros(2)] * latency
    angle = []

    def late(command, applied):  # the command answering tick k acts from tick k + 1 + latency
        in_flight.append(command)
        return in_flight.pop(0)

    def law(k, y, applied):
        extra = {"applied_voltage": applied} if feed_applied else {}
        angle.append(plant.position[0])
        return rt.compute(target, (0.0, 0.0), (0.0, 0.0), y, (0.0, 0.0), stamp=k * DT, **extra)

    run_loop(plant, law, int(round(seconds / DT)), actuate=late)
    return step_metrics(
        np.arange(len(angle)) * DT, np.array(angle), target[0], initial=0.0, t_step=0.0
    )


def test_the_applied_voltage_keeps_the_mpc_accurate_when_commands_are_late():
    """With every command two ticks late, planning from the applied voltages wins.

    The MPC that plans from the voltages really applied (measured: 1 % settling 116 ms, 0.7 %
    overshoot, within 10 ms of on time: 106 ms, 0.5 %) beats the one that takes its own commands
    as applied on time (162 ms, 2.5 %).
    """
    on_time = late_step(0, True)
    fed = late_step(2, True)
    blind = late_step(2, False)
    # settling times are whole ticks
    assert fed.settling_time <= on_time.settling_time + 0.01 + 1e-9
    assert fed.overshoot <= 1.5
    assert blind.settling_time >= fed.settling_time + 0.03
    assert blind.overshoot >= 1.5 * fed.overshoot
    assert abs(math.degrees(fed.steady_state_error)) <= 0.1


@pytest.mark.parametrize(
    "rate, mpc_rate", [(1000.0, 200.0), (500.0, 250.0), (250.0, 250.0), (2000.0, 200.0)]
)
def test_the_default_mpc_rate_divides_the_loop_rate(rate, mpc_rate):
    from pantograph_control.mpc_runtime import default_mpc_rate

    assert default_mpc_rate(rate) == pytest.approx(mpc_rate)
    rt = MpcRuntime([ServoModel(), ServoModel()], rate)
    assert rt.config.Ts == pytest.approx(1.0 / mpc_rate)
    with pytest.raises(DesignError, match="whole multiple"):
        MpcRuntime([ServoModel(), ServoModel()], 500.0, 200.0)


# --------------------------------------------------------------------------- quantised readings
def test_a_reading_corrects_the_estimate_only_by_its_distance_outside_the_count():
    from pantograph_control.mpc_estimator import AppliedVoltageEstimator, tick_config

    q = 2.0 * math.pi / 4096
    est = AppliedVoltageEstimator(tick_config(1.53, 0.0439, 0.01, DT, q), tick=DT, resolution=q)
    est.reset((0.0, 0.0))
    est.correct((0.4 * q, -0.4 * q))  # within half a count of the estimate: nothing learnt
    np.testing.assert_array_equal(est.state, np.zeros((2, 2)))
    np.testing.assert_array_equal(est.disturbance, np.zeros(2))
    est.correct((1.0 * q, -1.0 * q))  # half a count beyond: corrected as a reading of q / 2
    white = AppliedVoltageEstimator(
        tick_config(1.53, 0.0439, 0.01, DT, q), tick=DT, resolution=0.0
    )
    white.reset((0.0, 0.0))
    white.correct((0.5 * q, -0.5 * q))
    np.testing.assert_allclose(est.state, white.state, rtol=0, atol=1e-15)
    assert est.state[0, 0] > 0 and est.state[1, 0] < 0
    with pytest.raises(ValueError, match="tick"):
        AppliedVoltageEstimator(tick_config(1.53, 0.0439, 0.01, 2 * DT, q), tick=DT, resolution=q)
    with pytest.raises(DesignError, match="encoder_resolution"):
        runtime(encoder_resolution=-1e-3)


def test_the_count_band_quiets_the_command_along_the_circle():
    """A reading taken as a band of one count quiets the command along the circle.

    The pantograph_sim plant (4096-count encoder, friction, pose-dependent tau) along
    circle_joints with the shipped weights: the estimator that takes a reading as a band of one
    count, against the same estimator taking it as the angle.
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    def circle(**params):
        rt = runtime(input_rate_weight=0.5, velocity_weight=30.0, tracking_weight=6e4, **params)
        t0 = 1.5
        plant = PantographPlant(PlantConfig(), dt=DT)
        plant.reset(tuple(circle_joints(t0)))
        rt.reset(plant.measure())
        cmds, err = [], []

        def law(k, y, written):
            t_ref = t0 + (k - 1) * DT
            if k % rt.decimation == 0:
                rt.set_preview(PREVIEW, circle_joints(t_ref + PREVIEW))
            cmd = np.array(rt.compute(circle_joints(t_ref), (0.0, 0.0), (0.0, 0.0), y, (0.0, 0.0),
                                      stamp=k * DT, applied_voltage=written))
            cmds.append(cmd)
            err.append(plant.position - circle_joints(t0 + k * DT))
            return cmd

        run_loop(plant, law, 3000)
        c, e = np.array(cmds[500:]), np.array(err[500:])
        return np.abs(np.diff(c, axis=0)).sum() / (len(c) * DT), float(np.sqrt(np.mean(e ** 2)))

    tv_band, rms_band = circle()
    tv_white, rms_white = circle(encoder_resolution=0.0)
    assert tv_band < 0.6 * tv_white
    assert rms_band <= rms_white
    assert rms_band < math.radians(0.05)


def test_the_count_band_stays_quiet_on_late_real_time_ticks():
    """The count band's circle with the real-time driver's timing.

    The circle of test_the_count_band_quiets_the_command_along_the_circle with the real-time
    driver's timing: 30 % of the ticks late by up to 0.95 of a period (stamped when they ran), the
    plant advanced by the periods due since the first tick, at least one per tick
    (driver_node._periods_due). Counted as the driver counts them, the ticks keep the estimator on
    the plant: the command and the error stay near the punctual loop's (rounding the differences of
    the stamps instead measured 38.5 against 21.9 V/s and twice the error).
    """
    from pantograph_sim.plant import PantographPlant, PlantConfig

    def circle(late):
        rng = np.random.default_rng(7)
        rt = runtime(input_rate_weight=0.5, velocity_weight=30.0, tracking_weight=6e4)
        t0 = 1.5
        plant = PantographPlant(PlantConfig(), dt=DT)
        plant.reset(tuple(circle_joints(t0)))
        rt.reset(plant.measure())
        cmds, err = [], []
        done, cmd, applied = 0, np.zeros(2), np.zeros(2)
        for i in range(3000):
            wall = (i + (rng.uniform(0.0, late) if rng.random() < 0.3 else 0.0)) * DT
            if i > 0:
                for _ in range(max(1, round(wall / DT) - done)):
                    plant.step(applied)
                    done += 1
            y = plant.measure()
            applied = cmd
            t_ref = t0 + (done - 1) * DT
            if i % rt.decimation == 0:
                rt.set_preview(PREVIEW, circle_joints(t_ref + PREVIEW))
            cmd = np.array(rt.compute(circle_joints(t_ref), (0.0, 0.0), (0.0, 0.0), y, (0.0, 0.0),
                                      stamp=wall, applied_voltage=applied))
            cmds.append(cmd)
            err.append(plant.position - circle_joints(t0 + done * DT))
        c, e = np.array(cmds[500:]), np.array(err[500:])
        return np.abs(np.diff(c, axis=0)).sum() / (len(c) * DT), float(np.sqrt(np.mean(e ** 2)))

    tv_punctual, rms_punctual = circle(0.0)
    tv_late, rms_late = circle(0.95)
    assert tv_late < 1.25 * tv_punctual
    assert rms_late < 1.25 * rms_punctual


@pytest.mark.parametrize("stamps_ms, periods", [
    ((0.0, 1.0, 2.0, 3.0), (1, 1, 1)),
    ((0.0, 1.4, 2.45, 3.05, 4.0), (1, 1, 1, 1)),  # late by < half a period: one period each
    # late by more: the driver rounds its periods up, then 1 each
    ((0.0, 1.6, 3.4, 4.0), (2, 1, 1)),
    ((0.0, 3.2, 4.1, 6.0), (3, 1, 2)),  # missed ticks
    ((0.0, 1.0, 0.5), (1, 1)),  # before the last: still one period (a new grid)
    ((0.0, 1.0, 1000.0), (1, 100)),  # a gap beyond MAX_TICK_GAP
])
def test_late_stamps_count_the_periods_as_the_driver_does(stamps_ms, periods):
    """The MPC counts the driver's ticks from the stamps as the real-time driver does.

    The real-time driver advances its plant by the periods due from its first tick, at least one
    per tick (driver_node._periods_due); the MPC counts them the same way from the stamps, not by
    rounding the difference of two stamps (1.6 then 3.4 ms would be 2 + 2 against the plant's
    2 + 1).
    """
    rt = runtime()
    assert rt._ticks_since(stamps_ms[0] * 1e-3) == 1
    assert tuple(rt._ticks_since(s * 1e-3) for s in stamps_ms[1:]) == periods
