"""The compiled plant kernel against the Python reference, bit for bit.

``pantograph_sim._cplant``: friction modes (Stribeck, classic Coulomb, none), fractional and
whole-sample delays, asymmetry, coupling, configuration-dependent tau, every kind of disturbance,
measurement noise, zeroed encoders and resets, and the reference's errors for bad voltages. Only
``PANTOGRAPH_PURE_PYTHON_CORE=1`` skips it (colcon builds the kernel from setup.py).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from pantograph_sim import plant as plant_module
from pantograph_sim.plant import Disturbance, PantographPlant, PlantConfig
from pantograph_sim.plant import Sinusoid, simulate_open_loop

if os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") not in ("", "0"):
    pytest.skip("PANTOGRAPH_PURE_PYTHON_CORE is set: the compiled core is switched off",
                allow_module_level=True)

CASES = {
    "bench": (PlantConfig(), 0.001, None),
    "noise, coupling, every disturbance": (
        PlantConfig(measurement_noise_std=1e-4, coupling=0.02, seed=5), 0.001,
        Disturbance(input_step=(0.5, -0.3), input_step_time=0.0123,
                    input_sines=(Sinusoid(0.2, 3.0),),
                    output_sines=(Sinusoid(0.005, 0.5),),
                    measurement_sines=(Sinusoid(0.005, 50.0, 0.3),),
                    noise_std=1e-4, start_time=0.2345)),
    "fixed tau, step inside a period": (PlantConfig(configuration_dependent_tau=False), 0.0013,
                                        Disturbance(input_step=(0.2, 0.2), input_step_time=0.5)),
    "Coulomb, asymmetry, fractional delay": (
        PlantConfig().with_motors(coulomb_voltage=0.1, stribeck_velocity=0.0, asymmetry=0.1,
                                  delay=0.0035),
        0.002, None),
    "Stribeck to Coulomb": (PlantConfig().with_motors(coulomb_voltage=0.12,
                                                      stribeck_velocity=0.05), 0.001, None),
    "ideal": (PlantConfig.ideal(), 0.001, None),
}


def _run(cfg, dt, dist, compiled, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(0, 0.5, (n, 2)), axis=0).clip(-14, 14)
    u[n // 3:n // 3 + 300] = rng.uniform(-0.3, 0.3, (300, 2))  # inside the dead zone: sticking
    pl = PantographPlant(cfg, dt, compiled=compiled)
    assert pl.compiled is compiled
    pl.reset((0.1, -0.2), (0.0, 0.3))
    if dist is not None:
        pl.set_disturbance(dist)
    rows = []
    for k in range(n):
        v = u[k] if k % 3 else (u[k].tolist() if k % 2 else tuple(int(x) for x in u[k]))
        if k == n // 2:
            pl.zero_encoders()
        if k == 2 * n // 3:
            pl.reset((0.05, 0.05), seed=7)
            if dist is not None:
                pl.set_disturbance(dist)
        pl.step(v)
        rows.append([*pl.measure(), *pl.position, *pl.velocity, *pl.stuck, *pl.applied_voltage,
                     pl.time, pl.steps,
                     *pl.output, *pl.time_constants])
    return np.array(rows, dtype=float)


def test_the_kernel_is_built_and_used_by_default():
    assert plant_module._cplant is not None, \
        "pantograph_sim._cplant is not built (colcon runs setup.py)"
    assert PantographPlant().compiled


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_plant_agrees_bit_for_bit(case):
    cfg, dt, dist = CASES[case]
    ref = _run(cfg, dt, dist, compiled=False)
    fast = _run(cfg, dt, dist, compiled=True)
    bad = np.argwhere(ref != fast)
    assert bad.size == 0, f"first difference at step {bad[0][0]}, column {bad[0][1]}"
    assert ref[:, 6:8].any(), "the motors never stuck"


def test_open_loop_helper_and_bad_voltages():
    volts = np.column_stack([np.linspace(-12, 12, 500), np.sin(np.arange(500) / 20.0)])
    a = simulate_open_loop(PantographPlant(compiled=False), volts)
    b = simulate_open_loop(PantographPlant(compiled=True), volts)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    ref, fast = PantographPlant(compiled=False), PantographPlant(compiled=True)
    for bad in ((math.nan, 0.0), np.array([0.0, math.inf]), (1.0, 2.0, 3.0), "ab",
                np.zeros((2, 2))):
        msgs = []
        for p in (ref, fast):
            with pytest.raises(ValueError) as info:
                p.step(bad)
            msgs.append(str(info.value))
        assert msgs[0] == msgs[1]
    assert ref.steps == fast.steps == 0
