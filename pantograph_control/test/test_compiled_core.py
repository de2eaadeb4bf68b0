"""The compiled pure core against the Python reference, bit for bit.

The core: ``pantograph_control._ccore`` and ``pantograph_sim._cplant``.

Each observer x each linear controller closes the loop for a few seconds twice on the same inputs:
once with the compiled kernels (plant, observer, controller) and once with the Python reference
(``use_reference()``), with measurement noise, an input step and an output sinusoid, a reference
with steps (saturation, reference jumps, the integrator's anti-windup) and a smooth part
(feed-forward, friction compensation), a bumpless re-start mid-run and unusual input types on some
ticks (the kernels' slow path). Every public output of every tick must be identical.

The compiled modules must be built (colcon builds them from the packages' setup.py); only
``PANTOGRAPH_PURE_PYTHON_CORE=1`` skips these tests.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from pantograph_control import controllers, observers
from pantograph_control.configuration import LoopSettings, build_linear_controller, build_observer
from pantograph_control.controllers import (CONTROLLER_NAMES, OBSERVER_NAMES,
                                            StateFeedbackController)
from pantograph_sim import plant as plant_module
from pantograph_sim.plant import Disturbance, PantographPlant, PlantConfig, Sinusoid

if os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") not in ("", "0"):
    pytest.skip("PANTOGRAPH_PURE_PYTHON_CORE is set: the compiled core is switched off",
                allow_module_level=True)

RATE = 1000.0


def test_the_compiled_core_is_built_and_selected_by_default():
    assert observers._ccore is not None, ("pantograph_control._ccore is not built "
                                          "(colcon build runs setup.py)")
    assert plant_module._cplant is not None, "pantograph_sim._cplant is not built"
    settings = LoopSettings()
    assert build_observer(settings).compiled and build_linear_controller(settings).compiled
    assert PantographPlant().compiled
    assert not PantographPlant(compiled=False).compiled
    assert not observers.LuenbergerObserver(0.001, compiled=False).compiled


def _build(obs_name: str, ctrl_name: str, variant: int, compiled: bool):
    params: dict = {}
    limit = 10.0
    if ctrl_name.startswith("state_feedback"):
        params["anti_windup"] = ("conditional", "back_calculation", "none")[variant % 3]
    if variant == 1:
        limit = 4.0  # saturate on the steps
    settings = LoopSettings(controller=ctrl_name, observer=obs_name, rate=RATE,
                            voltage_limit=limit,
                            feedforward=variant != 2, dead_zone=0.15 if variant != 2 else 0.0,
                            controller_params=params)
    obs, ctrl = build_observer(settings), build_linear_controller(settings)
    motors = dict(coulomb_voltage=0.08, stribeck_velocity=(0.1, 0.0, 0.05)[variant % 3],
                  asymmetry=0.05 * variant)
    cfg = PlantConfig(measurement_noise_std=2e-4, coupling=0.01 * variant,
                      seed=3 + variant).with_motors(**motors)
    plant = PantographPlant(cfg, 1.0 / RATE)
    if not compiled:
        for part in (obs, ctrl, plant):
            part.use_reference()
    assert obs.compiled is compiled and ctrl.compiled is compiled and plant.compiled is compiled
    return obs, ctrl, plant


def _closed_loop(obs_name: str, ctrl_name: str, variant: int, compiled: bool,
                 seconds: float = 3.0) -> np.ndarray:
    obs, ctrl, plant = _build(obs_name, ctrl_name, variant, compiled)
    plant.reset((0.1, -0.1))
    plant.set_disturbance(Disturbance(input_step=(0.3, -0.2), input_step_time=0.5005,
                                      output_sines=(Sinusoid(0.005, 0.5),),
                                      measurement_sines=(Sinusoid(0.001, 50.0, 0.2),),
                                      start_time=0.2))
    y = plant.measure()
    est = obs.reset(y)
    ctrl.reset(est.position, est.velocity, np.zeros(2))
    u = np.zeros(2)
    rows = []
    n = int(seconds * RATE)
    for k in range(n):
        t = k / RATE
        ref = np.array([0.1 + 0.35 * (t > 0.3) + 0.05 * math.sin(3 * t), -0.1 - 0.45 * (t > 1.2)])
        rv = np.array([0.15 * math.cos(3 * t), 0.0])
        ra = np.array([-0.45 * math.sin(3 * t), 0.0])
        plant.step(u if k % 7 else u.tolist())
        y = plant.measure()
        est = obs.update(y, u if k % 3 else tuple(u.tolist()))
        if k % 11 == 5:  # unusual types: lists, an int, a float32 array (the kernels' slow path)
            out = ctrl.compute(list(ref), tuple(rv), ra.astype(np.float32), est.position.copy(),
                               [0, float(est.velocity[1])])
        elif k % 4 == 1:  # the reference when the command acts, from the caller (the node's)
            lead_velocity = np.array([0.15 * math.cos(3 * t + 0.036), 0.02 * (k % 3)])
            lead_acceleration = np.array([-0.45 * math.sin(3 * t + 0.036), 0.0])
            if k % 13 == 1:
                out = ctrl.compute(ref, rv, ra, est.position, est.velocity,
                                   lead_velocity.tolist(), lead_acceleration.astype(np.float32))
            else:
                out = ctrl.compute(ref, rv, ra, est.position, est.velocity, lead_velocity,
                                   lead_acceleration)
        else:
            out = ctrl.compute(ref, rv, ra, est.position, est.velocity)
        u = out.copy()
        if k == n // 2:  # a bumpless re-start (controller switch) and an observer reset
            ctrl.reset(est.position, est.velocity, u)
            obs.reset(est.position, est.velocity, u)
        if k == 2 * n // 3:
            plant.zero_encoders()
            obs.reset(plant.measure())
        integ = getattr(ctrl, "integrator", np.zeros(2))
        rows.append(np.concatenate([y, plant.position, plant.velocity, est.position, est.velocity,
                                    est.innovation,
                                    u, ctrl.error, ctrl.unsaturated, ctrl.saturated, integ,
                                    ctrl.friction_voltage]))
    end = [plant.applied_voltage, np.array(plant.stuck, float), plant.time_constants]
    if hasattr(obs, "delay_line"):
        end.append(obs.delay_line.buf.ravel())
    return np.array(rows), np.concatenate(end)


@pytest.mark.parametrize("obs_name", OBSERVER_NAMES)
@pytest.mark.parametrize("ctrl_name", CONTROLLER_NAMES)
def test_closed_loop_agrees_bit_for_bit(obs_name, ctrl_name):
    for variant in (0, 1, 2):
        ref, ref_end = _closed_loop(obs_name, ctrl_name, variant, compiled=False)
        fast, fast_end = _closed_loop(obs_name, ctrl_name, variant, compiled=True)
        bad = np.argwhere(ref != fast)
        assert bad.size == 0, (f"{obs_name} + {ctrl_name} (variant {variant}): first difference "
                               f"at tick {bad[0][0]}, column {bad[0][1]}: "
                               f"{ref[tuple(bad[0])]!r} vs "
                               f"{fast[tuple(bad[0])]!r}")
        np.testing.assert_array_equal(ref_end, fast_end)
        # the run exercised what it claims to
        assert np.abs(ref[:, 12]).max() > 0.5  # commands
        if variant == 1:
            assert ref[:, 18:20].any(), "no saturated tick"


def test_saturation_and_the_three_anti_windups_agree():
    for aw in ("conditional", "back_calculation", "none"):
        for mode in ("integral", "error"):
            pair = []
            for compiled in (False, True):
                c = StateFeedbackController([117.64, 2.7035], -1170.7, 0.001, reference_mode=mode,
                                            anti_windup=aw,
                                            feedforward=mode == "error", voltage_limit=3.0,
                                            dead_zone=0.2,
                                            integrator_deadband=1e-3, compiled=compiled)
                c.reset((0.0, 0.0), (0.0, 0.0), (1.0, -1.0))
                rows = []
                for k in range(400):
                    r = (0.3 if k > 20 else 0.0, -0.2 if k > 200 else 0.0)
                    y = (0.3 * (1 - math.exp(-k / 80.0)), -0.001 * k)
                    out = c.compute(r, (0.0, 0.0), (0.0, 0.0), y, (0.01, -0.02))
                    rows.append([*out, *c.integrator, *c.saturated, *c.unsaturated])
                pair.append(np.array(rows))
            np.testing.assert_array_equal(pair[0], pair[1])
            assert pair[0][:, 4:6].any()


@pytest.mark.parametrize("make", [
    lambda c: controllers.make_controller("state_feedback_lq", None, None, RATE,
                                          observer="kalman"),
    lambda c: controllers.make_controller("pv", None, None, RATE),
])
def test_bad_inputs_raise_the_reference_errors_and_change_nothing(make):
    ref, fast = make(None), make(None)
    ref.use_reference()
    assert fast.compiled and not ref.compiled
    for c in (ref, fast):
        c.reset((0.1, 0.0), (0.0, 0.0), (0.5, 0.0))
        c.compute((0.2, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0))
    for bad in ([(math.nan, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0)],
                [(0.2, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, math.inf), (0.0, 0.0)],
                [(0.2, 0.0, 1.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0)],
                [(0.2, 0.0), "xy", (0.0, 0.0), (0.1, 0.0), (0.0, 0.0)],
                [(0.2, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0), (0.1, math.nan),
                 (0.0, 0.0)],
                [(0.2, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0), (0.1, 0.0), None],
                [(0.2, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.0), (0.1, 0.0, 0.0),
                 (0.0, 0.0)]):
        errors = []
        for c in (ref, fast):
            with pytest.raises(ValueError) as info:
                c.compute(*bad)
            errors.append(str(info.value))
        assert errors[0] == errors[1]
    # and the next good call agrees
    a = ref.compute((0.25, 0.0), (0.1, 0.0), (0.0, 0.0), (0.12, 0.0), (0.05, 0.0)).copy()
    b = fast.compute((0.25, 0.0), (0.1, 0.0), (0.0, 0.0), (0.12, 0.0), (0.05, 0.0)).copy()
    np.testing.assert_array_equal(a, b)


def test_observer_bad_inputs_raise_the_reference_errors():
    for name in OBSERVER_NAMES:
        ref, fast = (controllers.make_observer(name, None, None, RATE) for _ in range(2))
        ref.use_reference()
        for o in (ref, fast):
            o.reset((0.1, -0.1))
            o.update((0.1, -0.1), (0.5, 0.5))
        for y, u in (((math.nan, 0.0), (0.0, 0.0)), ((0.0, 0.0), (0.0, math.inf)),
                     ((0.0, 0.0, 0.0), (0.0, 0.0))):
            msgs = []
            for o in (ref, fast):
                with pytest.raises(ValueError) as info:
                    o.update(y, u)
                msgs.append(str(info.value))
            assert msgs[0] == msgs[1]
        for y, u in ((np.array([0.11, -0.1]), 0.3), ([0, 0], np.array([1, 2])),
                     (np.float32([0.1, 0.2]), (1.0, 2.0))):
            a, b = ref.update(y, u).copy(), fast.update(y, u).copy()
            for f in ("position", "velocity", "innovation"):
                np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_use_reference_carries_the_state_over():
    """Detaching mid-run continues exactly where the compiled kernel was."""
    settings = LoopSettings(controller="state_feedback_lq", observer="luenberger", rate=RATE)
    runs = []
    for switch in (None, 700):
        obs, ctrl = build_observer(settings), build_linear_controller(settings)
        plant = PantographPlant(PlantConfig(measurement_noise_std=1e-4), 1.0 / RATE)
        plant.reset((0.05, 0.0))
        est = obs.reset(plant.measure())
        ctrl.reset(est.position, est.velocity, (0.0, 0.0))
        u = np.zeros(2)
        rows = []
        for k in range(1500):
            if k == switch:
                for part in (obs, ctrl, plant):
                    part.use_reference()
            plant.step(u)
            y = plant.measure()
            est = obs.update(y, u)
            u = ctrl.compute((0.3, -0.2), (0.0, 0.0), (0.0, 0.0), est.position,
                             est.velocity).copy()
            rows.append([*y, *u, *ctrl.integrator, *est.velocity])
        runs.append(np.array(rows))
    np.testing.assert_array_equal(runs[0], runs[1])
